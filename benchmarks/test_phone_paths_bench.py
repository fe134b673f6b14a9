"""benchmarks.phone_paths runs and writes its figures (tiny sizes; no timing asserted)."""

import json

from benchmarks import phone_paths


def test_phone_paths_benchmark_writes_its_figures(tmp_path):
    assert phone_paths.main(["--minutes", "1", "--tracks", "20", "--phones", "2",
                             "--out", str(tmp_path)]) == 0  # fmt: skip
    doc = json.loads((tmp_path / "phone_paths.json").read_text())
    assert doc["tracks"] == 20 and doc["seconds"] >= 0 and doc["peak_rss_mib"] > 0
    assert doc["learned_weight"] == 3.0  # PathConfig's default


def test_phone_paths_benchmark_without_the_learned_term(tmp_path):
    assert phone_paths.main(["--minutes", "1", "--tracks", "20", "--phones", "2",
                             "--learned-weight", "0", "--out", str(tmp_path)]) == 0  # fmt: skip
    assert json.loads((tmp_path / "phone_paths.json").read_text())["learned_weight"] == 0.0
