"""The house's layers as the docs state them (docs/architecture.md, axbycz/engine/__init__.py):
every import, at the top of a module or inside a function, runs down the layers, never up."""
import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: the parts of the package, from the ground up; a part imports only its own layer or lower ones
LAYERS = [
    {"errors", "findings", "presets", "result", "fleet", "factors", "kinematics"},
    {"engine"},
    {"calibration", "joints", "io", "verification"},
    {"planning", "streams", "online"},
    {"vision", "report", "compat"},
    {"sim"},
    {"__init__", "__main__", "cli"},
]

#: axbycz/engine/__init__.py: the engine's modules in four groups, each importing only its own
#: group or earlier ones
ENGINE_GROUPS = [
    {"stats", "threads", "linear", "graph", "optimizer", "residuals", "marginals", "shared_errors",
     "correspondence"},
    {"validation", "metrics", "reml", "noise_estimation", "observability", "bounds", "mistakes", "initialization"},
    {"params", "constraints", "problems", "request", "option_contract"},
    {"inputs", "fit", "covariance", "checks", "judgement", "fit_findings", "pipeline", "blocks", "groups",
     "__init__"},
]

FOLDERS = {"axbycz": "axbycz", "factors": "axbycz.factors", "kinematics": "axbycz.kinematics", "sim": "axbycz.sim"}


def _modules():
    """(dotted module name, path) of every module of the package."""
    for folder, dotted in FOLDERS.items():
        for d, _, files in os.walk(os.path.join(ROOT, folder)):
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(d, f), os.path.join(ROOT, folder))[:-3].replace(os.sep, ".")
                    yield f"{dotted}.{rel}".removesuffix(".__init__") if rel != "__init__" else dotted, \
                        os.path.join(d, f)


def _imports(path: str) -> set:
    names = set()
    for node in ast.walk(ast.parse(open(path, encoding="utf-8").read())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("axbycz"):
            names.add(node.module)
            names.update(f"{node.module}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(a.name for a in node.names if a.name.startswith("axbycz"))
    return names


def _part(dotted: str) -> str:
    parts = dotted.split(".")
    return "__init__" if len(parts) == 1 else parts[1]


def _layer(part: str) -> int:
    return next(i for i, layer in enumerate(LAYERS) if part in layer)


def test_every_part_has_a_layer():
    parts = {_part(m) for m, _ in _modules()}
    assert parts <= set().union(*LAYERS), parts - set().union(*LAYERS)


def test_imports_run_down_the_layers():
    known = {m for m, _ in _modules()}
    up = []
    for mod, path in _modules():
        for name in _imports(path):
            if name not in known:
                continue                        # a name imported from a module, not a module
            if _layer(_part(name)) > _layer(_part(mod)):
                up.append(f"{mod} imports {name}")
    assert not up, "\n".join(up)


def test_engine_groups_as_documented():
    group = {m: i for i, g in enumerate(ENGINE_GROUPS) for m in g}
    engine = [(m, p) for m, p in _modules() if _part(m) == "engine"]
    names = {m.split(".")[2] if m.count(".") >= 2 else "__init__" for m, _ in engine}
    assert names == set(group), names ^ set(group)
    later = []
    for mod, path in engine:
        own = mod.split(".")[2] if mod.count(".") >= 2 else "__init__"
        for name in _imports(path):
            if name.startswith("axbycz.engine.") and name.split(".")[2] in group:
                if group[name.split(".")[2]] > group[own]:
                    later.append(f"{own} imports {name}")
    assert not later, "\n".join(later)
