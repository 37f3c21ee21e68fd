"""The data pipeline takes its constants from rsmt_train.constants, and the preprocessing cache's
fingerprint follows the pipeline's code but not its comments or docstrings."""
import shutil
from pathlib import Path

from rsmt_train import constants, datasets, preprocess


def test_the_default_data_dir_sits_beside_the_repository(monkeypatch):
    monkeypatch.delenv("RSMT_DATA_DIR", raising=False)
    assert datasets.default_data_dir() == constants.ROOT.parent / "shared" / "data" / "mocap"
    assert preprocess.sampler_window_length(40) == constants.CONTEXT + 41


def test_the_code_fingerprint_ignores_comments_and_docstrings_but_not_code(tmp_path):
    src = Path(preprocess.__file__).parent
    for name in preprocess.PIPELINE_MODULES:
        shutil.copy(src / name, tmp_path / name)
    base = preprocess._code_hash(tmp_path)
    assert base == preprocess._code_hash()
    geo = tmp_path / "geometry.py"
    text = geo.read_text()
    geo.write_text(text.replace('"""', '"""Reworded. ', 1) + "\n# a trailing comment\n")
    assert preprocess._code_hash(tmp_path) == base
    consts = tmp_path / "constants.py"
    consts.write_text(consts.read_text().replace("CONTEXT = 10", "CONTEXT = 11"))
    assert preprocess._code_hash(tmp_path) != base
