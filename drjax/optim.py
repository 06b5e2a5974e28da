"""The optimiser of the DR network: AdamW, linear warm-up then cosine decay, gradient clipping."""

from __future__ import annotations

import optax

from drjax.errors import ConfigError


def learning_rate_schedule(train_config) -> optax.Schedule:
    """Linear warm-up from 0 to `learning_rate` over `warmup_steps`, then cosine decay to
    `learning_rate * end_learning_rate_factor` at `steps`."""
    steps = int(train_config.steps)
    warmup = int(train_config.warmup_steps)
    peak = float(train_config.learning_rate)
    if steps <= 0:
        raise ConfigError(f"config.train.steps must be > 0, got {steps}")
    if not 0 <= warmup <= steps:
        raise ConfigError(f"config.train.warmup_steps must be in [0, steps={steps}], got {warmup}")
    if not peak > 0:
        raise ConfigError(f"config.train.learning_rate must be > 0, got {peak}")
    return optax.warmup_cosine_decay_schedule(
        init_value=0.0,
        peak_value=peak,
        warmup_steps=warmup,
        decay_steps=max(steps, warmup + 1),
        end_value=peak * float(train_config.end_learning_rate_factor),
    )


def make_optimizer(train_config) -> optax.GradientTransformation:
    """Clip the global gradient norm, then AdamW on the schedule above."""
    clip = float(train_config.grad_clip_norm)
    if not clip > 0:
        raise ConfigError(f"config.train.grad_clip_norm must be > 0, got {clip}")
    return optax.chain(
        optax.clip_by_global_norm(clip),
        optax.adamw(learning_rate_schedule(train_config),
                    weight_decay=float(train_config.weight_decay)),
    )
