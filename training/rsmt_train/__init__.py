"""rsmt_train: the RSMT networks, data pipeline, export and evaluation for the rsmt runtime.

Modules named after the data path: `bvh` -> `datasets` -> `preprocess` -> `nets` (torch) ->
`train` (torch) -> `export` (torch) -> `bundle` -> `check` (torch) / `rollout` -> `evaluate`.
Everything except nets/train/export/check imports without torch.
"""
