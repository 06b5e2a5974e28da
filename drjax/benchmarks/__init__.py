"""Speed benchmark of drjax against a PyTorch twin of its U-Net (`drjax bench`).

- `workload`: the shared problem (shapes, deterministic inputs, the loss) in numpy.
- `jax_side` / `torch_twin`: one framework each; torch is imported only by `torch_twin`.
- `worker`: a subprocess that serves one framework and one task over stdin/stdout, so every
  framework has its own process (separate peak memory) and the two can be timed alternately.
- `harness`: runs the workers alternately, collects the table, the JSON and the roofline.
- `render_speed`: pairs per second of the synthetic world, alone and with SGBM (what
  `drjax prepare --source synthetic` costs; `python -m drjax.benchmarks.render_speed`).
"""
