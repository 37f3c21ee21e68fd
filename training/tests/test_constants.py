"""The data pipeline's own copies of the shared constants (see rsmt_train.constants) agree with them."""
from rsmt_train import constants, datasets, geometry, preprocess


def test_the_data_pipeline_copies_of_the_shared_constants_agree(monkeypatch):
    assert preprocess.CONTEXT_FRAMES == constants.CONTEXT
    assert geometry.EPS == constants.EPS32
    monkeypatch.delenv("RSMT_DATA_DIR", raising=False)
    assert datasets.default_data_dir() == constants.ROOT.parent / "shared" / "data" / "mocap"
