#!/usr/bin/env bash
# Runs a command under tcmalloc: bash launch/with_tcmalloc.sh drjax train --config ... (any command).
# Why: on CPU, glibc's malloc hands XLA's large per-step buffers back to the kernel and gets them
# again as fresh pages, so a training step spends about a fifth of its CPU time in page faults;
# tcmalloc told never to release memory (TCMALLOC_RELEASE_RATE=0) reuses them. Measured on the
# paper's one-step arm: 1.44 -> 1.16 s per step, the same numbers (docs/PERFORMANCE.md).
# Where the library is missing (Debian/Ubuntu: apt-get install libtcmalloc-minimal4) the command
# runs as it is, with a note.
set -euo pipefail
if [[ $# -eq 0 ]]; then
  echo "usage: bash launch/with_tcmalloc.sh COMMAND [ARGS...]" >&2
  exit 2
fi
lib=$(ldconfig -p 2>/dev/null | awk '$1 == "libtcmalloc_minimal.so.4" {print $NF; exit}' || true)
if [[ -z "$lib" ]]; then
  echo "with_tcmalloc.sh: libtcmalloc_minimal.so.4 not found (apt-get install" \
       "libtcmalloc-minimal4); running with the system allocator" >&2
  exec "$@"
fi
export LD_PRELOAD="$lib${LD_PRELOAD:+:$LD_PRELOAD}"
export TCMALLOC_RELEASE_RATE="${TCMALLOC_RELEASE_RATE:-0}"
exec "$@"
