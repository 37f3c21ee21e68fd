"""rsmt_train: the RSMT networks, data pipeline, training, export and evaluation for the rsmt runtime.

The modules in layers; each line imports only from itself and the lines above it:
- `constants`, `config`, `layout`, `geometry`, `skeleton`, `bvh`, `features`, `post`, `metrics`,
  `synthetic`: shared numbers, sizes and hyperparameters, and the math the runtime mirrors;
- `datasets` -> `preprocess`, `augment` -> `pack` -> `train_data`: the data pipeline (and the turn warp);
- `rot_stats`, `bundle`, `rollout`, `goldens`: the bundle format, the reference loop, the golden files;
- `nets`, `attention` -> `losses`, `batches` -> `graphs` -> `parallel` -> `runs` -> `stages` -> `train`: the
  networks and training;
- `official`, `export`, `check`, `fixtures`, `finetune`, `size_study`, `speed`, `drift`: what uses a trained model;
- `style_classifier`, `evaluation` -> `evaluate`: the evaluation suite and its command line.

These modules need torch: `nets`, `attention`, `official`, `graphs`, `batches`, `losses`, `parallel`,
`runs`, `stages`, `train`, `export`, `check`, `fixtures`, `finetune`, `size_study`, `speed`, `drift`. The others import
without it (the `fast` test suite). `tests/test_imports.py` checks the import graph.
"""
