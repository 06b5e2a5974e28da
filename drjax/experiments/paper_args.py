"""The paper experiment's command-line values: arm names, training seeds per arm, the runs one
invocation trains (`--runs ARM:SEED,...`) and the step budget. Pure parsing: each raises one
ConfigError naming the choices."""

from __future__ import annotations

from collections.abc import Mapping

from drjax.errors import ConfigError

ARMS = ("M", "A", "A_s", "O", "O+M")
DEFAULT_TRAINING_SEEDS = 2  # per arm: the least; parse_training_seeds adds where needed


def parse_arms(text: str | None) -> tuple[str, ...]:
    """"M,A,..." as arm names in ARMS order; ConfigError naming the choices for another name."""
    if not text:
        return ARMS
    asked = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in asked if name not in ARMS]
    if unknown or not asked:
        raise ConfigError(f"--arms: no arm named {', '.join(map(repr, unknown)) or repr(text)}; "
                          f"choose from {', '.join(ARMS)}")
    return tuple(arm for arm in ARMS if arm in asked)


def parse_training_seeds(value: str | int | Mapping[str, int] | None) -> dict[str, int]:
    """Training seeds per arm from `--training-seeds`: "K" (every arm K), "K,ARM=N,..." (those
    arms N, the rest K) or "ARM=N,..." (the rest DEFAULT_TRAINING_SEEDS); an int or a mapping
    the same way. The issue adds seeds where a comparison is not precise yet, so one arm may
    have more than another. ConfigError listing the choices for anything else, or for O+M with
    more seeds than O (O+M:k trains on O:k's disparities)."""
    if value is None:
        value = DEFAULT_TRAINING_SEEDS
    if isinstance(value, int):
        items = [str(value)]
    elif isinstance(value, Mapping):
        items = [f"{arm}={count}" for arm, count in value.items()]
    else:
        items = [item.strip() for item in str(value).split(",") if item.strip()]
    default, counts, bad = DEFAULT_TRAINING_SEEDS, {}, []
    for position, item in enumerate(items):
        arm, sep, count = item.rpartition("=")
        if not count.isdigit() or (sep and arm not in ARMS) or (not sep and position > 0):
            bad.append(item)
        elif int(count) < 1:
            raise ConfigError(f"--training-seeds must be >= 1, got {item}")
        elif sep:
            counts[arm] = int(count)
        else:
            default = int(count)
    if bad or not items:
        raise ConfigError(
            f"--training-seeds: {', '.join(map(repr, bad)) or repr(value)} is not K or ARM=K; "
            f"give K (every arm), then ARM=K for the arms that need more, ARM among "
            f"{', '.join(ARMS)}, e.g. --training-seeds 2,M=3,A=3")
    counts = {arm: counts.get(arm, default) for arm in ARMS}
    if counts["O+M"] > counts["O"]:
        raise ConfigError(f"--training-seeds: O+M has {counts['O+M']} seeds and O "
                          f"{counts['O']}; O+M:k trains on O:k's disparities, so give O at "
                          "least as many")
    return counts


def parse_runs(text: str | None, training_seeds: int | str | Mapping[str, int]
               ) -> tuple[tuple[str, int], ...] | None:
    """"M:0,A:1" as (arm, training seed index) pairs in grid order ("budget" alone: only the
    budget curve); ConfigError listing the choices for anything else. None: not given.
    training_seeds: as parse_training_seeds takes it."""
    if text is None:
        return None
    counts = parse_training_seeds(training_seeds)
    runs, bad = set(), []
    for item in (part.strip() for part in text.split(",")):
        if not item or item == "budget":
            continue
        arm, sep, index = item.rpartition(":")
        if not sep or arm not in ARMS or not index.isdigit() or \
                not 0 <= int(index) < counts[arm]:
            bad.append(item)
        else:
            runs.add((arm, int(index)))
    if bad or (not runs and "budget" not in text):
        if len(set(counts.values())) == 1:
            ranges = f"0 to {counts['M'] - 1} (--training-seeds {counts['M']})"
        else:
            ranges = "0 to the arm's seeds - 1 (--training-seeds: " + ", ".join(
                f"{arm} {counts[arm]}" for arm in ARMS) + ")"
        raise ConfigError(
            f"--runs: {', '.join(map(repr, bad)) or repr(text)} is not ARM:SEED; choose ARM from "
            f"{', '.join(ARMS)} and SEED from {ranges}, e.g. --runs M:0,A:1 (or budget)")
    return tuple((arm, seed) for arm in ARMS for seed in range(counts[arm])
                 if (arm, seed) in runs)


def parse_budget(text: str | int | None) -> int | str:
    """A positive step count or "auto"; ConfigError naming both choices otherwise."""
    if text is None or text == "auto":
        return "auto"
    try:
        value = int(text)
    except (TypeError, ValueError):
        value = 0
    if value < 1 or str(text).strip() != str(value):
        raise ConfigError(f"--budget: {text!r} is neither a positive step count nor 'auto'; "
                          "choose N (optimizer steps, e.g. 4000) or auto")
    return value
