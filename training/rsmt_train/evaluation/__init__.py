"""The evaluation suite behind `python -m rsmt_train.evaluate` (docs/evaluation.md). No torch.

`protocol` (conditions, methods, metrics) -> `data` (takes, windows, style clips, per-condition
arrays) -> `methods` (baselines, the runtime driver, the batched reference loop) -> `scoring`
(per-window terms, aggregates, quality targets) -> `report` (report.json, report.md, plots);
`suite.evaluate` runs them all for one `suite.EvalConfig`.
"""
