"""`trackfuse evaluate` end to end on small sequence folders written by the test."""

from __future__ import annotations

import json

import pytest

from trackfuse.cli import main

INI = """[Sequence]
name={name}
imDir=img1
frameRate=10
seqLength=30
imWidth=640
imHeight=480
imExt=.jpg
"""


def _write_seq(root, name):
    seq = root / f"folder-{name}"
    (seq / "gt").mkdir(parents=True)
    (seq / "det").mkdir()
    (seq / "phones").mkdir()
    (seq / "seqinfo.ini").write_text(INI.format(name=name))
    gt, det = [], []
    for f in range(1, 31):
        gt.append(f"{f},1,{100 + 2 * f},100,50,100,1,1,1")
        gt.append(f"{f},2,400,{50 + f},40,90,1,1,1")
        det.append(f"{f},-1,{100 + 2 * f},100,50,100,0.9,-1,-1,-1")
        if not 10 <= f <= 24:  # person 2 undetected for 1.5 s
            det.append(f"{f},-1,400,{50 + f},40,90,0.8,-1,-1,-1")
    (seq / "gt" / "gt.txt").write_text("\n".join(gt) + "\n")
    (seq / "det" / "det.txt").write_text("\n".join(det) + "\n")
    (seq / "phones" / "owners.csv").write_text("phone_id,gt_id\nph1,1\nph2,2\n")
    return seq


def _write_tracks(out, phones=True):
    out.mkdir(parents=True)
    txt, csv = [], ["frame,track_id,left,top,width,height,depth_m,score,source,state,phone_id"]
    for f in range(1, 31):
        txt.append(f"{f},5,{100 + 2 * f},100,50,100,1,-1,-1,-1")
        csv.append(f"{f},5,{100 + 2 * f},100,50,100,,1,detected,observed,{'ph1' if phones else ''}")
        if f < 20:  # track 6 follows person 2 through half of its gap, then is lost
            src, state = ("kalman", "occluded") if f >= 10 else ("detected", "observed")
            txt.append(f"{f},6,400,{50 + f},40,90,1,-1,-1,-1")
            csv.append(f"{f},6,400,{50 + f},40,90,,1,{src},{state},{'ph1' if phones else ''}")
    # a box wholly outside the image: in tracks.csv only (not evaluated, its phone not counted)
    csv.append(f"20,6,700,60,40,90,,1,kalman,out_of_view,{'ph1' if phones else ''}")
    (out / "tracks.txt").write_text("\n".join(txt) + "\n")
    (out / "tracks.csv").write_text("\n".join(csv) + "\n")


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_evaluate_cli_pairs_and_json(tmp_path, capsys):
    a = _write_seq(tmp_path, "SEQ-A")
    _write_tracks(tmp_path / "runs" / "SEQ-A")
    out_json = tmp_path / "m.json"
    rc = main(["evaluate", str(a), "--tracks", str(tmp_path / "runs"), "--json", str(out_json)])
    assert rc == 0
    table = capsys.readouterr().out
    assert "SEQ-A" in table and "COMBINED" in table and "HOTA" in table
    res = json.loads(out_json.read_text())
    assert set(res) == {"sequences", "combined"}
    m = res["sequences"]["SEQ-A"]
    for key in ("HOTA", "DetA", "AssA", "LocA", "MOTA", "MOTP", "IDF1", "IDP", "IDR", "IDSW",
                "FP", "FN", "MT", "ML", "Frag", "occluded_recall", "occluded_iou",
                "occluded_recall_short", "occluded_recall_long", "occluded_iou_short",
                "occluded_iou_long", "phone_IDP", "owner_phone_recall"):  # fmt: skip
        assert key in m, key
    for key in ("IDSW", "FP", "FN", "MT", "ML", "Frag"):
        assert isinstance(m[key], int)
    assert m["FN"] == 11 and m["FP"] == 0 and m["IDSW"] == 0
    # person 2's 15-frame gap is long (1.5 s at 10 Hz): track 6 covers 10 of its frames
    assert m["occluded_boxes_long"] == 15 and m["occluded_recall_long"] == pytest.approx(10 / 15)
    assert m["occluded_recall_short"] is None
    # track 5 (person 1) carries ph1: right; track 6 (person 2) carries ph1 too: wrong
    assert m["phone_IDP"] == pytest.approx(30 / 49)
    assert 0 <= m["HOTA"] <= 1 and 0 <= m["MOTP"] <= 1
    assert res["combined"]["FN"] == 11


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_evaluate_cli_one_dir_per_sequence_and_combined(tmp_path):
    a, b = _write_seq(tmp_path, "SEQ-A"), _write_seq(tmp_path, "SEQ-B")
    _write_tracks(tmp_path / "ta", phones=False)
    _write_tracks(tmp_path / "tb", phones=False)
    out_json = tmp_path / "m.json"
    rc = main(["evaluate", str(a), str(b), "--tracks", str(tmp_path / "ta"), str(tmp_path / "tb"),
               "--json", str(out_json)])  # fmt: skip
    assert rc == 0
    res = json.loads(out_json.read_text())
    assert set(res["sequences"]) == {"SEQ-A", "SEQ-B"}
    assert res["combined"]["FN"] == 22 and res["combined"]["GT_Dets"] == 120
    assert res["combined"]["HOTA"] == pytest.approx(res["sequences"]["SEQ-A"]["HOTA"])
    assert "phone_IDP" not in res["combined"]  # no phone ids in tracks.csv


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_evaluate_cli_errors_name_the_file(tmp_path, capsys):
    a = _write_seq(tmp_path, "SEQ-A")
    assert main(["evaluate", str(a), "--tracks", str(tmp_path / "nowhere")]) == 1
    assert "nowhere" in capsys.readouterr().err
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "tracks.txt").write_text("1,5,10,10,20,20,1,-1,-1,-1\n99,5,10,10,20,20,1,-1,-1,-1\n")
    assert main(["evaluate", str(a), "--tracks", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "tracks.txt" in err and "frame 99" in err


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_evaluate_cli_det_override_and_no_det(tmp_path):
    a = _write_seq(tmp_path, "SEQ-A")
    _write_tracks(tmp_path / "t", phones=False)
    full = tmp_path / "full_det.txt"  # both people detected in every frame: nothing occluded
    full.write_text(
        "".join(
            f"{f},-1,{100 + 2 * f},100,50,100,0.9,-1,-1,-1\n{f},-1,400,{50 + f},40,90,0.9,-1,-1,-1\n"
            for f in range(1, 31)
        )
    )
    out_json = tmp_path / "m.json"
    args = ["evaluate", str(a), "--tracks", str(tmp_path / "t"), "--json", str(out_json)]
    assert main([*args, "--det", str(full)]) == 0
    m = json.loads(out_json.read_text())["sequences"]["SEQ-A"]
    assert m["occluded_boxes"] == 0 and m["occluded_recall"] is None
    (a / "det" / "det.txt").unlink()
    assert main(args) == 0
    m = json.loads(out_json.read_text())["sequences"]["SEQ-A"]
    assert m["occluded_recall"] is None and m["occluded_iou_long"] is None
    assert main([*args, "--det", str(full), str(full)]) == 1  # one per sequence


def test_abstaining_on_a_whole_sequence_counts_its_owners_as_uncovered(tmp_path):
    """`evaluate_folder(all_owners=True)`: a run whose tracks.csv carries no phone still has
    identity counts (its owners' frames, none covered), so `combine` pools them; by default
    (a camera-only run) there are none."""
    from trackfuse.metrics.evaluate import combine, evaluate_folder

    a, b = _write_seq(tmp_path, "SEQ-A"), _write_seq(tmp_path, "SEQ-B")
    _write_tracks(tmp_path / "ta", phones=True)
    _write_tracks(tmp_path / "tb", phones=False)
    assert evaluate_folder(b, tmp_path / "tb").identity is None
    got = evaluate_folder(b, tmp_path / "tb", all_owners=True).identity
    assert got is not None and got.assigned == 0 and got.owner_frames > 0
    assert got.owner_frames_correct == 0
    one = evaluate_folder(a, tmp_path / "ta").metrics()["owner_phone_recall"]
    both = combine([evaluate_folder(a, tmp_path / "ta", all_owners=True),
                    evaluate_folder(b, tmp_path / "tb", all_owners=True)]).metrics()  # fmt: skip
    assert both["owner_phone_recall"] == pytest.approx(one / 2)
