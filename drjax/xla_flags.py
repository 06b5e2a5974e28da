"""Fast XLA CPU flags, appended to XLA_FLAGS before JAX is first imported.

Why: jaxlib 0.10.2 routes CPU convolutions through YNNPACK by default, and its 3x3 convolution
weight gradients run 2-3x slower on our cores than XLA's own path (docs/PERFORMANCE.md). An
empty YNN fusion list turns that routing off. The flag only affects the CPU backend, so the same
setting is harmless on a GPU or TPU.

A user who sets any of these flags keeps their value; the opt-out is DRJAX_NO_XLA_FLAGS=1.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping

FAST_CPU_FLAGS: dict[str, str] = {
    "--xla_cpu_experimental_ynn_fusion_type": "",
}


def with_fast_cpu_flags(xla_flags: str, flags: dict[str, str] = FAST_CPU_FLAGS) -> str:
    """Return `xla_flags` with every flag in `flags` appended unless it is already named."""
    present = {token.split("=", 1)[0] for token in xla_flags.split()}
    extra = [f"{name}={value}" for name, value in flags.items() if name not in present]
    return " ".join([xla_flags.strip(), *extra]).strip()


def apply_fast_cpu_flags(environ: MutableMapping[str, str] | None = None) -> bool:
    """Append the fast CPU flags to environ["XLA_FLAGS"]; True when JAX can still see them.

    Must run before the first `import jax` of the process (XLA reads the flags once, at backend
    start); afterwards it still edits the variable but returns False.
    """
    env = os.environ if environ is None else environ
    if env.get("DRJAX_NO_XLA_FLAGS", "") not in ("", "0"):
        return False
    env["XLA_FLAGS"] = with_fast_cpu_flags(env.get("XLA_FLAGS", ""))
    return "jax" not in sys.modules
