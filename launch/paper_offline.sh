#!/usr/bin/env bash
# Runs of the paper's comparisons on a borrowed machine with no internet (one GPU, say) whose
# Python already has JAX: drjax's missing dependencies install from a folder of wheels, the runs
# train in the background from the committed records, and the new records come back as one file.
#
#   bash launch/paper_offline.sh start WHEELS OUT RUNS [ARGS]  # install, start `--runs RUNS`
#   bash launch/paper_offline.sh wait OUT SECONDS        # until the runs end or SECONDS pass
#   bash launch/paper_offline.sh pack OUT                # OUT/paper_runs.tgz, OUT/paper.log
#
# RUNS is `drjax experiment paper --runs` (e.g. O:0,O:1,O+M:0,O+M:1); ARGS go to it too. The
# records start as a copy of $PAPER_RECORDS (default docs/learned/paper_runs), so recorded runs (the budget curve, the backbone, finished
# arms) are reused, never retrained. Back home:
#   tar xzf paper_runs.tgz -C docs/learned
#   drjax experiment paper --out runs/paper --publish docs/learned --runs M:0
# (a recorded run: nothing trains, the tables are regenerated). An interrupted run keeps its
# checkpoints under OUT/paper: `start` again on the same machine resumes it.
set -euo pipefail
cd "$(dirname "$0")/.."
verb=${1:?"usage: $0 start WHEELS OUT RUNS | wait OUT SECONDS | pack OUT"}

case "$verb" in
  start)
    wheels=${2:?WHEELS}; out=${3:?OUT}; runs=${4:?RUNS}; shift 4
    mkdir -p "$out"
    # Only what the machine lacks, from the folder alone, into OUT/site (the machine's own
    # environment may be read-only); drjax itself runs from this checkout.
    shopt -s nullglob
    found=("$wheels"/*.whl)
    [ ${#found[@]} -eq 0 ] || python3 -m pip install --quiet --no-index --no-deps \
      --target "$out/site" "${found[@]}"
    export PYTHONPATH="$PWD:$(cd "$out" && pwd)/site${PYTHONPATH:+:$PYTHONPATH}"
    [ -d "$out/records" ] || cp -r "${PAPER_RECORDS:-docs/learned/paper_runs}" "$out/records"
    python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee "$out/paper.log"
    setsid nohup python3 -m drjax experiment paper --out "$out/paper" --records "$out/records" \
      --budget auto --runs "$runs" "$@" >> "$out/paper.log" 2>&1 < /dev/null &
    echo $! > "$out/paper.pid"
    echo "started: --runs $runs (log $out/paper.log)"
    ;;
  wait)
    out=${2:?OUT}; seconds=${3:?SECONDS}
    pid=$(cat "$out/paper.pid")
    end=$((SECONDS + seconds))
    while kill -0 "$pid" 2> /dev/null && [ $SECONDS -lt $end ]; do sleep 5; done
    if kill -0 "$pid" 2> /dev/null; then echo "still running"; else echo "finished"; fi
    tail -n 5 "$out/paper.log"
    ;;
  pack)
    out=${2:?OUT}
    tar czf "$out/paper_runs.tgz" -C "$out" --transform "s,^records,paper_runs," records
    echo "packed: $out/paper_runs.tgz"
    ;;
  *)
    echo "unknown verb '$verb': use start, wait or pack" >&2
    exit 2
    ;;
esac
