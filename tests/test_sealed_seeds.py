"""No config, launch script or shipped manifest trains or chooses on a sealed scene seed
(drjax.experiments.seeds): the sealed test set stays unseen until the final tables."""

import importlib.util
import json
import pathlib
import re
import shlex
import sys

import pytest

from drjax import configuration
from drjax.experiments import seeds

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIGS = sorted((ROOT / "configs").glob("*.py"))
LAUNCH = sorted((ROOT / "launch").glob("*.sh")) + sorted((ROOT / "launch").glob("*.sbatch"))
MANIFESTS = sorted(ROOT.glob("drjax/*/weights/manifest.json"))


def seed_values(tree, path=""):
    """(path, value) of every key named seed, *_seed or seeds, at any depth."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            where = f"{path}/{key}"
            if key == "seed" or str(key).endswith("_seed") or key == "seeds":
                for item in value if isinstance(value, list | tuple) else [value]:
                    yield where, item
            yield from seed_values(value, where)
    elif isinstance(tree, list | tuple):
        for index, value in enumerate(tree):
            yield from seed_values(value, f"{path}[{index}]")


def table_integers(row, path=""):
    """Integers of a stage-table row outside its dict of config changes (those are checked in
    the loaded configs): the row's scene seed and pair count."""
    if isinstance(row, bool):
        return
    if isinstance(row, int):
        yield path, row
    elif isinstance(row, list | tuple):
        for index, value in enumerate(row):
            yield from table_integers(value, f"{path}[{index}]")


def load_module(path: pathlib.Path):
    spec = importlib.util.spec_from_file_location(f"_sealed_check_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    sys.path.insert(0, str(path.parent))
    try:
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


def config_seeds(path: pathlib.Path):
    """(where, seed) of a config file: its get_config() and every row of a STAGES table."""
    config = configuration.load_config(path)
    yield from ((f"{path.name}{w}", s) for w, s in seed_values(config.to_dict()))
    stages = getattr(load_module(path), "STAGES", None) or {}
    for name, row in stages.items():
        staged = configuration.load_config(f"{path}:stage={name}")
        yield from ((f"{path.name}:stage={name}{w}", s) for w, s in seed_values(staged.to_dict()))
        yield from ((f"{path.name} STAGES[{name!r}]{w}", s) for w, s in table_integers(row))


def launch_seeds(text: str):
    """Seeds a shell script passes: literal `--seed N` / `seed=N`, and the arguments at the
    seed's position in calls of a function whose body passes `--seed "$K"` (followed through
    functions that hand it on)."""
    body_of, found = {}, []
    for match in re.finditer(r"^(\w+)\(\)\s*\{(.*?)^\}", text, re.S | re.M):
        body_of[match.group(1)] = match.group(2)
    for match in re.finditer(r"(?:--seed[ =]|\bseed=)[\"']?(\d+)", text):
        found.append(("literal", int(match.group(1))))
    position = {name: int(m.group(1)) for name, body in body_of.items()
                for m in [re.search(r"--seed[ =][\"']?\$\{?(\d+)", body)] if m}
    changed = True
    while changed:  # a function that calls a seed-taking function with "$K" at its seed slot
        changed = False
        for name, body in body_of.items():
            for callee, slot in list(position.items()):
                for line in body.splitlines():
                    words = _words(line)
                    if words[:1] == [callee] and len(words) > slot:
                        hit = re.fullmatch(r"\$\{?(\d+)\}?", words[slot])
                        if hit and position.get(name) != int(hit.group(1)):
                            position[name], changed = int(hit.group(1)), True
    outside = text
    for match in re.finditer(r"^(\w+)\(\)\s*\{(.*?)^\}", text, re.S | re.M):
        outside = outside.replace(match.group(0), "")
    for line in outside.splitlines():
        words = _words(line)
        if words and words[0] in position and len(words) > position[words[0]]:
            value = words[position[words[0]]]
            if value.isdigit():
                found.append((" ".join(words[:4]), int(value)))
    return found


def _words(line: str) -> list[str]:
    line = line.split(" #", 1)[0].strip()
    if not line or line.startswith("#"):
        return []
    try:
        return shlex.split(line)
    except ValueError:
        return line.split()


def test_the_seed_roles_do_not_overlap():
    assert seeds.SEALED_TEST_SEEDS and all(seeds.is_sealed(s) for s in seeds.SEALED_TEST_SEEDS)
    assert not any(seeds.is_sealed(s) for s in seeds.VALIDATION_SEEDS)
    assert seeds.SEALED_PAIRS >= 600
    from drjax.experiments import paper

    assert paper.FULL.sealed_pairs >= 600 and paper.FULL.train_pairs >= 1000


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_no_config_trains_on_a_sealed_seed(path):
    sealed = [(where, s) for where, s in config_seeds(path) if seeds.is_sealed(s)]
    assert not sealed, f"sealed scene seeds {seeds.SEALED_RANGE} used: {sealed}"


def test_no_launch_script_trains_on_a_sealed_seed():
    assert LAUNCH
    sealed = [(p.name, where, s) for p in LAUNCH for where, s in launch_seeds(p.read_text())
              if seeds.is_sealed(s)]
    assert not sealed, f"sealed scene seeds {seeds.SEALED_RANGE} used: {sealed}"


@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_a_launch_script_seed_from_a_variable_comes_from_a_checked_config_table(path):
    """A `--seed "$a"` that is no function argument reads a stage table of configs/, whose
    rows test_no_config_trains_on_a_sealed_seed checks."""
    text = path.read_text()
    variable = re.findall(r"--seed[ =][\"']?\$\{?([A-Za-z_]\w*)", text)
    if variable:
        tables = set(re.findall(r"configs/(\w+)\.py", text))
        assert tables & {p.stem for p in CONFIGS}, (
            f"--seed from ${variable[0]} and no configs/ table named: nothing checks its values")


@pytest.mark.parametrize("path", MANIFESTS, ids=lambda p: p.parent.parent.name)
def test_no_shipped_weights_were_trained_or_chosen_on_a_sealed_seed(path):
    values = list(seed_values(json.loads(path.read_text())))
    assert values, "a manifest that records no seed cannot be checked"
    sealed = [(where, s) for where, s in values if seeds.is_sealed(s)]
    assert not sealed, f"sealed scene seeds {seeds.SEALED_RANGE} used: {sealed}"


def test_the_checks_find_a_sealed_seed_where_one_is_used(tmp_path):
    """Each check catches a planted use: a config key, a stage-table row, a script's literal
    flag and a function argument, a manifest key."""
    sealed = seeds.SEALED_TEST_SEEDS[0]
    (tmp_path / "base.py").write_text(
        "import ml_collections\n\ndef get_config(arg=None):\n"
        "    c = ml_collections.ConfigDict()\n    c.seed = 0\n"
        "    c.data = ml_collections.ConfigDict({'seed': 5})\n"
        f"    if arg == 'stage=b':\n        c.seed = {sealed}\n    return c\n"
        f"STAGES = {{'a': (None, {sealed}, 800, {{}}, 'why'), 'b': ('a', 3, 800, {{}}, '')}}\n")
    found = dict(config_seeds(tmp_path / "base.py"))
    assert found["base.py:stage=b/seed"] == sealed and found["base.py STAGES['a'][1]"] == sealed
    script = ("prep() {  # DIR SEED\n  drjax prepare --data-dir \"$1\" --seed \"$2\"\n}\n"
              "stage() {  # N SEED\n  prep \"dir$1\" \"$2\"\n}\n"
              f"prep out 7\nstage 3 {sealed}\ndrjax prepare --seed {sealed + 1}\n")
    assert sorted(s for _, s in launch_seeds(script)) == [7, sealed, sealed + 1]
    manifest = {"init_from": {"data": {"seed": sealed}}, "data_seed": 4}
    assert sorted(s for _, s in seed_values(manifest)) == [4, sealed]
