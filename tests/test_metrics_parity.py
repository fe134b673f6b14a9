"""Parity of trackfuse's metrics with TrackEval's reference run (MOT17 train) and with the
py-motmetrics expected values (TUD-Campus, TUD-Stadtmitte). Data: ../shared/data (skipped
when absent; never copied into the repository)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from trackfuse.metrics import (
    clear_identity,
    combine_clear,
    combine_hota,
    hota,
    prepare_sequence,
)

MOT17 = ["02", "04", "05", "09", "10", "11", "13"]
REF_RUN = "TrackEval-reference-MOT17/trackers/mot_challenge/MOT17-train/MoTT_20221127"
ATOL = 1e-3


def _load(path):
    return np.loadtxt(path, delimiter=",", ndmin=2)


@pytest.fixture(scope="module")
def mot17_results(shared_data):
    ref = pd.read_csv(shared_data / REF_RUN / "pedestrian_detailed.csv").set_index("seq")
    out = {}
    for s in MOT17:
        name = f"MOT17-{s}-FRCNN"
        g = _load(shared_data / "MOT17" / "train" / name / "gt" / "gt.txt")
        t = _load(shared_data / REF_RUN / "data" / f"{name}.txt")
        n = int(ref.loc[name, "CLR_Frames"])
        seq = prepare_sequence(
            g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6],
            num_frames=n, gt_consider=g[:, 6], gt_classes=g[:, 7], name=name,
        )  # fmt: skip
        assert seq.benchmark == "MOT16+"
        out[name] = (hota(seq), clear_identity(seq)[0], seq)
    return ref, out


@pytest.mark.parametrize("seq", [f"MOT17-{s}-FRCNN" for s in MOT17])
def test_trackeval_parity_per_sequence(mot17_results, seq):
    ref, out = mot17_results
    h, c, prepared = out[seq]
    r = ref.loc[seq]
    hs, cr = h.summary(), c.ratios()
    # the preprocessing keeps exactly TrackEval's gt and tracker boxes
    assert prepared.num_gt_dets == r["GT_Dets"]
    assert prepared.num_tracker_dets == r["Dets"]
    assert len(prepared.unique_gt_ids) == r["GT_IDs"]
    assert hs["HOTA"] == pytest.approx(r["HOTA___AUC"], abs=1e-9)
    assert hs["DetA"] == pytest.approx(r["DetA___AUC"], abs=1e-9)
    assert hs["AssA"] == pytest.approx(r["AssA___AUC"], abs=1e-9)
    assert hs["LocA"] == pytest.approx(r["LocA___AUC"], abs=1e-9)
    assert cr["IDF1"] == pytest.approx(r["IDF1"], abs=ATOL)
    assert cr["MOTA"] == pytest.approx(r["MOTA"], abs=ATOL)
    assert c.idtp == r["IDTP"]
    # per-alpha HOTA too
    alphas = [f"HOTA___{a}" for a in range(5, 100, 5)]
    np.testing.assert_allclose(h.hota_alpha, r[alphas].to_numpy(float), atol=1e-9)


def test_trackeval_parity_combined(mot17_results):
    ref, out = mot17_results
    r = ref.loc["COMBINED"]  # the 21 MOT17 sequences: 3 detector copies of the same 7
    hs = combine_hota([v[0] for v in out.values()]).summary()
    cr = combine_clear([v[1] for v in out.values()]).ratios()
    assert hs["HOTA"] == pytest.approx(r["HOTA___AUC"], abs=1e-9)
    assert hs["AssA"] == pytest.approx(r["AssA___AUC"], abs=1e-9)
    assert hs["DetA"] == pytest.approx(r["DetA___AUC"], abs=1e-9)
    assert cr["MOTA"] == pytest.approx(r["MOTA"], abs=ATOL)
    assert cr["IDF1"] == pytest.approx(r["IDF1"], abs=ATOL)


# py-motmetrics' test_motchallenge_files, EXPECTED_METRICS.md (all rows, no filtering)
EXPECTED = {
    "TUD-Campus": dict(
        IDF1=0.557659, IDP=0.729730, IDR=0.451253, Recall=0.582173, Precision=0.941441,
        GT_IDs=8, MT=1, PT=6, ML=1, FP=13, FN=150, IDSW=7, Frag=7, MOTA=0.526462,
        motp_distance=0.277201,
    ),
    "TUD-Stadtmitte": dict(
        IDF1=0.644619, IDP=0.819760, IDR=0.531142, Recall=0.608997, Precision=0.939920,
        GT_IDs=10, MT=5, PT=4, ML=1, FP=45, FN=452, IDSW=7, Frag=6, MOTA=0.564014,
        motp_distance=0.345904,
    ),
    "OVERALL": dict(
        IDF1=0.624296, IDP=0.799176, IDR=0.512211, Recall=0.602640, Precision=0.940268,
        GT_IDs=18, MT=6, PT=10, ML=2, FP=58, FN=602, IDSW=14, Frag=13, MOTA=0.555116,
        motp_distance=0.330177,
    ),
}  # fmt: skip


def _flat(c):
    out = dict(c.ratios())
    out.update(
        GT_IDs=c.gt_ids, MT=c.mt, PT=c.pt, ML=c.ml, FP=c.fp, FN=c.fn, IDSW=c.switches, Frag=c.frag
    )
    return out


def test_motmetrics_expected_values(shared_data):
    parts = []
    for name in ("TUD-Campus", "TUD-Stadtmitte"):
        base = shared_data / "py-motmetrics" / name
        g, t = _load(base / "gt.txt"), _load(base / "test.txt")
        n = int(max(g[:, 0].max(), t[:, 0].max()))
        seq = prepare_sequence(
            g[:, 0], g[:, 1], g[:, 2:6], t[:, 0], t[:, 1], t[:, 2:6],
            num_frames=n, gt_consider=g[:, 6], name=name, benchmark="MOT15",
        )  # fmt: skip
        c, _ = clear_identity(seq)
        parts.append(c)
        got = _flat(c)
        for key, want in EXPECTED[name].items():
            assert got[key] == pytest.approx(want, abs=ATOL), (name, key)
    got = _flat(combine_clear(parts))
    for key, want in EXPECTED["OVERALL"].items():
        assert got[key] == pytest.approx(want, abs=ATOL), ("OVERALL", key)
