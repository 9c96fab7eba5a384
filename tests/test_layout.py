"""The package's layout follows the data flow: no import circles, no import that runs back up the flow, small modules.

Imports are read with `ast` from the sources (module-level and function-level alike, `if
TYPE_CHECKING:` blocks too), so that a lazy import inside a function counts as much as one at
the top. Stages, in the order of the data:

    model < cell < control < operators < teach < recording < replay < report < export < calibration < batch < sweep
    < cli < bench

and below all of them the foundations (errors, names, config, files, paths, signals, console, jit,
the package itself), which import no stage.
"""

import ast
from pathlib import Path

import pytest

import wtp

PACKAGE = Path(wtp.__file__).parent
STAGES = ("model", "cell", "control", "operators", "teach", "recording", "replay", "report", "export", "calibration",
          "batch", "sweep", "cli", "bench")
FOUNDATIONS = ("wtp", "wtp.errors", "wtp.names", "wtp.config", "wtp.files", "wtp.paths", "wtp.jit", "wtp.signals",
               "wtp.console")
FOUNDATION_ORDER = {name: i for i, name in enumerate(("wtp", "wtp.errors", "wtp.names", "wtp.paths", "wtp.files",
                                                      "wtp.signals", "wtp.console", "wtp.config", "wtp.jit"))}
MAX_LINES = 600
LARGER: dict[str, str] = {
    # module: why it stays above MAX_LINES (none today)
}
# Imports that run back up the flow on purpose, each with its reason.
ALLOWED_UPWARD = {
    # The teach session is where a session's pieces are wired (plant, operator, controller, recorder): it writes
    # the recording, whose format the next stage defines and the replay and report read.
    ("wtp.teach.session", "wtp.recording.channels"): "the teach session writes teach.mcap",
    ("wtp.teach.session", "wtp.recording.writer"): "the teach session writes teach.mcap",
    ("wtp.teach.session", "wtp.recording.scene"): "the teach session writes teach.mcap's /scene",
}


def _modules() -> dict[str, Path]:
    modules = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        if "shipped" in parts:
            continue
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        modules[name] = path
    return modules


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The wtp modules `name` imports, resolved to modules (not names inside them)."""
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # `from wtp.x import y`: y is a module if wtp.x.y is one, else a name in wtp.x
            targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
        for target in targets:
            while target and target not in MODULES:  # `import wtp.a.b.c` of a name: its module
                target = target.rpartition(".")[0]
            if target.startswith("wtp") and target != name:
                found.add(target)
    return found


GRAPH = {name: _imports(name, path) for name, path in MODULES.items()}


def _stage(module: str) -> int:
    """Rank in the flow: foundations below every stage (-1), then the STAGES in order."""
    if module in FOUNDATIONS:
        return -1
    return STAGES.index(module.split(".")[1])


def test_every_module_is_a_foundation_or_in_a_stage():
    unplaced = [m for m in MODULES if m not in FOUNDATIONS and m.split(".")[1] not in STAGES]
    assert not unplaced, f"modules outside the flow's stages (add them to a stage or FOUNDATIONS): {unplaced}"


def test_no_import_runs_back_up_the_flow():
    upward = []
    for importer, imported in sorted((a, b) for a, targets in GRAPH.items() for b in targets):
        if (importer, imported) in ALLOWED_UPWARD or imported == "wtp":
            continue
        if importer in FOUNDATIONS:
            bad = imported not in FOUNDATIONS or FOUNDATION_ORDER[imported] > FOUNDATION_ORDER[importer]
        else:
            bad = _stage(imported) > _stage(importer)
        if bad:
            upward.append(f"{importer} -> {imported}")
    assert not upward, "imports that run back up the flow:\n  " + "\n  ".join(upward)


def test_no_import_circles():
    """No cycle among wtp's modules (Tarjan's strongly connected components)."""
    index, low, on_stack, stack, cycles = {}, {}, set(), [], []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in GRAPH[node]:
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for node in sorted(GRAPH):
        if node not in index:
            visit(node)
    assert not cycles, f"import circles: {cycles}"


def test_the_checks_see_function_level_imports():
    """The graph holds lazy imports inside functions (the CLI's are all lazy)."""
    assert "wtp.cli.teach" in GRAPH["wtp.cli.app"]
    assert "wtp.teach.session" in GRAPH["wtp.cli.teach"]


@pytest.mark.parametrize("module", sorted(MODULES))
def test_modules_are_small(module):
    lines = MODULES[module].read_text(encoding="utf-8").count("\n")
    if module in LARGER:
        return
    assert lines <= MAX_LINES, f"{module}: {lines} lines (> {MAX_LINES}); split it by stage or say why in LARGER"
