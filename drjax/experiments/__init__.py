"""The paper's experiments, each a function that writes its tables and figures under a folder.

- `kfold.run_kfold`: k-fold fine-tuning and evaluation (Table 2).
- `ablation.run_ablation`: multiplicative vs additive residual, same budget (Table 4).
- `analysis`: quadratic error analysis (Fig. 2) and shading images (Fig. 1).
- `crosscal.run_cross_calibration`: a model evaluated on a camera with another f*b.
- `embedded`: all of them on the embedded default (synthetic world + SGBM), from nothing
  (`default` is its old name, kept as an alias).
- `paper`: the paper's comparisons on a sealed test set, five arms (`drjax experiment paper`);
  `paper_args` its command-line values, `paper_records` its committed per-run records,
  `paper_report` its tables and verdicts, `paper_arm_m` arm M's figures and shipping decision.
- `seeds`: which synthetic scene seeds are for what (the sealed test set among them).
- `results`: docs/RESULTS.md regenerated from one command.
"""
