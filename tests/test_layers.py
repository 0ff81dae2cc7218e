"""The package's shape: layers one way (import-linter), no import cycles, no private
names taken from another module, and a linear core that never names an effect."""
import ast
import subprocess
import sys
from pathlib import Path

import pytest

from twin.effects import REGISTRY

ROOT = Path(__file__).resolve().parents[1] / "twin"


def modules() -> dict[str, Path]:
    out = {}
    for path in ROOT.rglob("*.py"):
        parts = path.relative_to(ROOT.parent).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


MODULES = modules()


def imports(name: str, path: Path):
    """(target module, imported names) of every import in the module, function-level ones included."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name, []
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1] + ([base] if base else []))
            for a in node.names:
                sub = f"{base}.{a.name}"
                yield (sub, []) if sub in MODULES else (base, [a.name])


def graph() -> dict[str, set[str]]:
    return {name: {t for t, _ in imports(name, path) if t in MODULES and t != name}
            for name, path in MODULES.items()}


def test_the_layers_contract_holds():
    exe = Path(sys.executable).with_name("lint-imports")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "importlinter.cli"]
    run = subprocess.run(cmd, cwd=ROOT.parent, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "0 broken" in run.stdout


def test_no_import_cycle():
    edges = graph()
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):   # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            scc = []
            while True:
                w = stack.pop()
                on.discard(w)
                scc.append(w)
                if w == v:
                    break
            if len(scc) > 1:
                cycles.append(sorted(scc))

    for v in edges:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_no_private_name_from_another_module():
    found = []
    for name, path in MODULES.items():
        for target, names in imports(name, path):
            if target.startswith("twin") and target != name:
                found += [f"{name} imports {target}.{n}" for n in names if n.startswith("_") and not n.startswith("__")]
            if target.split(".")[-1].startswith("_") and target.startswith("twin") and target != "twin.__main__":
                found.append(f"{name} imports private module {target}")
    assert not found, found


@pytest.mark.parametrize("name", [n for n in MODULES if any(p.startswith(("linear", "harmonic"))
                                                            for p in n.split(".")[1:])])
def test_the_linear_core_names_no_effect(name):
    tree = ast.parse(MODULES[name].read_text())
    literals = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert not literals & set(REGISTRY), f"{name} names effects {sorted(literals & set(REGISTRY))}"
