"""The package layering stays true: every import (top-level or inside a function) points down
the list of DESIGN.md / the README's Layout, never up."""

from __future__ import annotations

import ast
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "kinesics"

#: Layers from the bottom up; a module may import its own layer and those below it.
LAYERS = ["", "motion", "audio", "capture", "graph", "learn", "runtime", "modelcheck", "model",
          "synth", "evaluation", "serve", "cli", "__main__"]
#: Root modules everything may use.
SHARED = {"errors", "fileio", "cache", "_lazy", "", "__init__", "__version__"}


def _layer(module: str) -> str:
    parts = module.split(".")
    assert parts[0] == "kinesics"
    head = parts[1] if len(parts) > 1 else ""
    return "" if head in SHARED else head


def _imports(path: Path, root: Path = SRC) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    parts = ("kinesics",) + path.relative_to(root).with_suffix("").parts
    # the package a relative import starts from: the module's own for an __init__.py
    pkg = list(parts[:-1])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith("kinesics")]
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative import: resolve against the package
                base = pkg[: len(pkg) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
                out.append((node.lineno, mod))
            elif node.module and node.module.startswith("kinesics"):
                mod = node.module
                if mod == "kinesics":  # from kinesics import cli  -> the named submodules
                    out += [(node.lineno, f"kinesics.{a.name}") for a in node.names]
                else:
                    out.append((node.lineno, mod))
    return sorted(out)


def test_every_layer_exists_in_the_source():
    found = {p.name if p.is_dir() else p.stem for p in SRC.iterdir()
             if not p.name.startswith((".", "__pycache__")) and p.name != "__init__.py"
             and (p.is_dir() or p.suffix == ".py")}
    unknown = found - set(LAYERS) - SHARED
    assert not unknown, f"modules outside the layer list: {unknown}"


def violations(root: Path = SRC) -> list[str]:
    """Every import in the tree under ``root`` (a ``kinesics`` package) that points up."""
    bad = []
    for path in sorted(root.rglob("*.py")):
        own = _layer(".".join(("kinesics",) + path.relative_to(root).with_suffix("").parts))
        for line, mod in _imports(path, root):
            other = _layer(mod)
            if LAYERS.index(other) > LAYERS.index(own):
                bad.append(f"{path.relative_to(root.parent)}:{line}: {own or 'root'} imports "
                           f"{mod} ({other})")
    return bad


def test_imports_point_down_the_layers():
    bad = violations()
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    """Planted violations are found: an import hidden inside a function, a relative one, and
    ``from kinesics import cli``; imports down the list are not reported."""
    pkg = tmp_path / "kinesics" / "learn"
    pkg.mkdir(parents=True)
    (pkg / "x.py").write_text("from kinesics.graph import build_graph\n"
                              "from ..motion import Motion\n"
                              "def f():\n    from kinesics.runtime import ListenerSession\n"
                              "from ..runtime import session\n"
                              "from kinesics import cli\n")
    bad = violations(tmp_path / "kinesics")
    assert [b.split(": ", 1)[1] for b in bad] == [
        "learn imports kinesics.runtime (runtime)", "learn imports kinesics.runtime (runtime)",
        "learn imports kinesics.cli (cli)"]


def test_motion_and_audio_import_nothing_above_them_and_nothing_imports_cli():
    for path in sorted(SRC.rglob("*.py")):
        own = _layer(".".join(("kinesics",) + path.relative_to(SRC).with_suffix("").parts))
        for line, mod in _imports(path):
            other = _layer(mod)
            if own in ("motion", "audio"):
                assert other in ("", own), f"{path}:{line} imports {mod}"
            if own not in ("cli", "__main__"):
                assert other != "cli", f"{path}:{line} imports {mod}"
            if own == "learn":
                assert other != "runtime", f"{path}:{line}: learn imports {mod}"
