"""The drjax-internal import graph has no cycle, counting imports inside functions.

A cycle hidden behind function-level imports still couples the modules: neither can be read,
tested or moved without the other. The graph is read from the AST of every module, so it sees
every `import` statement wherever it sits (module level, function body, `if TYPE_CHECKING`).
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "drjax"
ROOT = Path(__file__).resolve().parent.parent / PACKAGE


def _module_name(path: Path) -> str:
  parts = list(path.relative_to(ROOT.parent).with_suffix("").parts)
  if parts[-1] == "__init__":
    parts.pop()
  return ".".join(parts)


def _modules() -> dict[str, Path]:
  return {_module_name(p): p for p in sorted(ROOT.rglob("*.py"))}


def _resolve(name: str, modules: dict[str, Path]) -> str | None:
  """The longest prefix of dotted `name` that is a drjax module (`a.b.func` -> `a.b`)."""
  while name:
    if name in modules:
      return name
    name = name.rpartition(".")[0]
  return None


def _imports(module: str, path: Path, modules: dict[str, Path]) -> set[str]:
  """drjax modules that `module` imports anywhere in its source."""
  is_package = path.name == "__init__.py"
  package = module if is_package else module.rpartition(".")[0]
  found: set[str] = set()
  for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
    if isinstance(node, ast.Import):
      names = [alias.name for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
      if node.level:
        base = package.split(".")
        base = base[: len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
      else:
        prefix = node.module or ""
      # `from pkg import sub` imports pkg.sub when sub is a module, else a name of pkg.
      names = [f"{prefix}.{alias.name}" for alias in node.names]
    else:
      continue
    for name in names:
      if name == PACKAGE or name.startswith(PACKAGE + "."):
        target = _resolve(name, modules)
        if target and target != module:
          found.add(target)
  return found


def import_graph() -> dict[str, set[str]]:
  modules = _modules()
  return {m: _imports(m, p, modules) for m, p in modules.items()}


def _parent_packages(module: str) -> list[str]:
  parts = module.split(".")
  return [".".join(parts[:i]) for i in range(1, len(parts))]


def find_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
  """Strongly connected components of more than one module (Tarjan), each sorted.

  An edge from a module to its own parent packages is dropped: importing `drjax.a.b` runs
  `drjax/a/__init__.py` first, whatever the source says, so those edges are implied for every
  module and a package that re-exports its submodules is not a cycle.
  """
  graph = {m: {t for t in ts if t not in _parent_packages(m)} for m, ts in graph.items()}
  index: dict[str, int] = {}
  low: dict[str, int] = {}
  stack: list[str] = []
  on_stack: set[str] = set()
  components: list[list[str]] = []

  def visit(node: str) -> None:
    index[node] = low[node] = len(index)
    stack.append(node)
    on_stack.add(node)
    for succ in sorted(graph.get(node, ())):
      if succ not in index:
        visit(succ)
        low[node] = min(low[node], low[succ])
      elif succ in on_stack:
        low[node] = min(low[node], index[succ])
    if low[node] == index[node]:
      component = []
      while True:
        member = stack.pop()
        on_stack.discard(member)
        component.append(member)
        if member == node:
          break
      if len(component) > 1:
        components.append(sorted(component))

  for node in sorted(graph):
    if node not in index:
      visit(node)
  return components


def _cycle_path(component: list[str], graph: dict[str, set[str]]) -> list[str]:
  """The shortest loop through the component's first module, for a readable failure message."""
  members, start = set(component), component[0]
  previous: dict[str, str] = {}
  frontier = [start]
  while frontier:
    following = []
    for node in frontier:
      for succ in sorted(graph[node] & members):
        if succ == start:
          path = [node]
          while path[-1] != start:
            path.append(previous[path[-1]])
          return path[::-1] + [start]
        if succ not in previous:
          previous[succ] = node
          following.append(succ)
    frontier = following
  return component


def test_graph_sees_function_level_and_relative_imports(tmp_path):
  """The reader resolves the import forms drjax uses, so a miss cannot hide a cycle."""
  modules = {m: Path() for m in ("drjax", "drjax.a", "drjax.pkg", "drjax.pkg.b", "drjax.pkg.c")}
  src = tmp_path / "c.py"
  src.write_text(
      "def f():\n  from drjax import a\n  from . import b\n  import drjax.pkg as p\n"
      "from drjax.a import thing\n"
  )
  assert _imports("drjax.pkg.c", src, modules) == {"drjax.a", "drjax.pkg.b", "drjax.pkg"}
  assert find_cycles({"x": {"y"}, "y": {"z"}, "z": {"x"}, "w": {"x"}}) == [["x", "y", "z"]]
  assert find_cycles({"drjax.p": {"drjax.p.m"}, "drjax.p.m": {"drjax.p"}}) == []


def test_no_import_cycle_between_drjax_modules():
  graph = import_graph()
  assert len(graph) > 50, "the scan found too few modules to be looking at drjax"
  cycles = find_cycles(graph)
  graph = {m: {t for t in ts if t not in _parent_packages(m)} for m, ts in graph.items()}
  message = "\n".join(
      f"cycle of {len(c)} modules: {', '.join(c)}\n  e.g. {' -> '.join(_cycle_path(c, graph))}"
      for c in cycles
  )
  assert not cycles, "drjax modules import each other in a loop:\n" + message
