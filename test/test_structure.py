"""The package's shape, read from its source with ast (imports at module level and inside functions).

* no import cycle between modules;
* the top-level folders (and top-level modules) of umvic_ros form a DAG, in the order LAYERS, which
  the README's layout section states;
* rclpy only under nodes/; mujoco never under model/, control/, params/, runtime/;
* nodes/controller_node.py at most 400 lines, no module over 600 lines;
* every public function, class and method has a docstring;
* no comment, docstring, config comment or message speaks of issues, sessions, helpers, owners or
  contract sections.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "umvic_ros"

#: lowest first: a folder may import only the ones before it
LAYERS = ("paths", "model", "control", "params", "runtime", "sim", "bags", "nodes", "plots", "experiments",
          "report", "bench", "demo")


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = list(p.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _imports(mod: str, path: Path) -> set[str]:
    """Modules of umvic_ros (and third-party top-level names) that ``mod`` imports anywhere."""
    tree = ast.parse(path.read_text())
    pkg = mod if path.name == "__init__.py" else mod.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            sub = [f"{name}.{a.name}" for a in node.names if f"{name}.{a.name}" in MODULES]
            out.update(sub if sub and all(f"{name}.{a.name}" in MODULES for a in node.names) else [name] + sub)
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module" and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            out.add(node.args[0].value)
    return out


IMPORTS = {m: _imports(m, p) for m, p in MODULES.items()}


def _internal(m: str) -> set[str]:
    return {t for t in IMPORTS[m] if t in MODULES and t != m}


def _layer(m: str) -> str:
    parts = m.split(".")
    return parts[1] if len(parts) > 1 else "(package)"


def test_no_import_cycle_between_modules():
    graph = {m: _internal(m) for m in MODULES}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for t in sorted(graph[m]):
            if state.get(t) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(t):] + [t]))
            if t not in state:
                visit(t)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_top_level_folders_form_the_stated_dag():
    rank = {name: i for i, name in enumerate(LAYERS)}
    bad = []
    for m in MODULES:
        a = _layer(m)
        if a == "(package)":
            continue
        assert a in rank, f"{m}: top-level folder or module {a!r} is not in LAYERS {LAYERS}"
        for t in _internal(m):
            b = _layer(t)
            if b != "(package)" and b != a and rank[b] > rank[a]:
                bad.append(f"{m} ({a}) imports {t} ({b})")
    assert not bad, "a folder imports a folder above it:\n" + "\n".join(bad)


def test_readme_states_the_layer_order():
    text = (ROOT / "README.md").read_text()
    line = next((ln for ln in text.splitlines() if ln.strip().startswith("layers:")), None)
    assert line is not None, "README layout section: no 'layers:' line"
    assert tuple(re.findall(r"[a-z_]+", line.split(":", 1)[1])) == LAYERS, line


def _uses(m: str, top: str) -> bool:
    return any(t == top or t.startswith(top + ".") for t in IMPORTS[m])


def test_rclpy_only_under_nodes():
    bad = [m for m in MODULES if _uses(m, "rclpy") and _layer(m) != "nodes"]
    assert not bad, bad


def test_no_mujoco_below_sim():
    bad = [m for m in MODULES if _uses(m, "mujoco") and _layer(m) in ("model", "control", "params", "runtime")]
    assert not bad, bad


def test_module_sizes():
    sizes = {m: len(p.read_text().splitlines()) for m, p in MODULES.items()}
    assert sizes["umvic_ros.nodes.controller_node"] <= 400, sizes["umvic_ros.nodes.controller_node"]
    big = {m: n for m, n in sizes.items() if n > 600}
    assert not big, big


def _public_defs(tree: ast.Module):
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and not node.name.startswith("_"):
            yield node.name, node
            if isinstance(node, ast.ClassDef):
                for sub in node.body:
                    if isinstance(sub, (ast.FunctionDef, ast.AsyncFunctionDef)) and not sub.name.startswith("_"):
                        yield f"{node.name}.{sub.name}", sub


def test_every_public_function_and_method_has_a_docstring():
    missing = []
    for m, p in MODULES.items():
        tree = ast.parse(p.read_text())
        if ast.get_docstring(tree) is None:
            missing.append(f"{m} (module)")
        for name, node in _public_defs(tree):
            if isinstance(node, ast.FunctionDef) and any(
                    isinstance(d, ast.Attribute) and d.attr in ("setter", "deleter") for d in node.decorator_list):
                continue
            if ast.get_docstring(node) is None:
                missing.append(f"{m}.{name}")
    assert not missing, f"{len(missing)} without a docstring:\n" + "\n".join(missing)


#: words that tell how the code was written instead of what it does
HISTORY = re.compile(r"\b(issues? ?#?\d+|CONTRACTS( section)?|helper [A-Z]\b|session[- ]?\d+|"
                     r"(this|earlier|previous|last|first) session|the \w+ engineer|\w+ owners?\b|owner\b|"
                     r"A1 report)", re.IGNORECASE)


@pytest.mark.parametrize("folder", ["umvic_ros", "config", "launch"])
def test_no_history_in_code_or_config(folder):
    base = ROOT / folder
    if not base.exists():
        pytest.skip(f"no {folder}/")
    hits = []
    for p in sorted(base.rglob("*")):
        if p.suffix not in (".py", ".yaml", ".yml", ".xml", ".cfg", ".rviz") or not p.is_file():
            continue
        for i, line in enumerate(p.read_text().splitlines(), 1):
            if HISTORY.search(line):
                hits.append(f"{p.relative_to(ROOT)}:{i}: {line.strip()[:100]}")
    assert not hits, "\n".join(hits)
