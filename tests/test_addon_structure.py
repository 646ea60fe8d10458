"""The add-on's structure (issue #24): its runtime state lives in core/state.py, no module writes
another module's attributes, and its modules import each other without circles (deferred
imports inside functions count). Static checks of the source: no Blender needed."""

import ast
from pathlib import Path

ADDON = Path(__file__).resolve().parent.parent / "addon"


def modules():
    """{dotted name relative to the add-on ('core.face'): parsed tree}."""
    out = {}
    for path in sorted(ADDON.rglob("*.py")):
        parts = path.relative_to(ADDON).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = (path, ast.parse(path.read_text()))
    return out


def _package(name, path):
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def imported_addon_modules(name, path, tree, known):
    """{local alias: dotted add-on module} for every relative import in the module (also those
    inside functions)."""
    found = {}
    for node in ast.walk(tree):
        if not isinstance(node, ast.ImportFrom) or not node.level:
            continue
        base = _package(name, path).split(".") if _package(name, path) else []
        base = base[:len(base) - (node.level - 1)] if node.level > 1 else base
        prefix = ".".join(base + ([node.module] if node.module else []))
        for alias in node.names:
            full = f"{prefix}.{alias.name}" if prefix else alias.name
            if full in known:  # `from . import face` / `from .core import face as face_core`
                found[alias.asname or alias.name] = full
            elif prefix in known:  # `from .view import resolve`: a dependency on module `prefix`
                found[f"<{prefix}>"] = prefix
    return found


def test_no_module_writes_another_modules_attributes():
    known = modules()
    writes = []
    for name, (path, tree) in known.items():
        aliases = imported_addon_modules(name, path, tree, known)
        for node in ast.walk(tree):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target] if isinstance(node, ast.AugAssign) else []
            for target in targets:
                if isinstance(target, ast.Attribute) and isinstance(target.value, ast.Name) and target.value.id in aliases:
                    writes.append(f"{path.relative_to(ADDON)}:{node.lineno} writes {target.value.id}.{target.attr}")
    assert not writes, "\n".join(writes)


def test_runtime_state_has_one_owner():
    """No `global` statements, and no module-level mutable containers outside core/state.py
    (constants are tuples or UPPER_CASE)."""
    found = []
    for name, (path, tree) in modules().items():
        for node in ast.walk(tree):
            if isinstance(node, ast.Global):
                found.append(f"{path.relative_to(ADDON)}:{node.lineno} global {', '.join(node.names)}")
        if name == "core.state":
            continue
        for node in tree.body:
            if not isinstance(node, ast.Assign):
                continue
            mutable = isinstance(node.value, (ast.Dict, ast.List, ast.Set)) or (
                isinstance(node.value, ast.Call) and getattr(node.value.func, "attr", getattr(node.value.func, "id", ""))
                in ("dict", "list", "set", "OrderedDict", "defaultdict"))
            names = [t.id for t in node.targets if isinstance(t, ast.Name)]
            if mutable and not all(n.isupper() for n in names):
                found.append(f"{path.relative_to(ADDON)}:{node.lineno} module-level {', '.join(names)}")
    assert not found, "\n".join(found)


def test_addon_modules_import_without_circles():
    known = modules()
    graph = {name: set(imported_addon_modules(name, path, tree, known).values()) - {name}
             for name, (path, tree) in known.items()}
    # A package's __init__ importing its submodules is how registration works, not a layer.
    graph[""] = set()
    cycles, state, stack = [], {}, []

    def visit(node):
        state[node] = "open"
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                cycles.append(" -> ".join(stack[stack.index(nxt):] + [nxt]))
            elif nxt not in state:
                visit(nxt)
        stack.pop()
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node)
    assert not cycles, "import circles:\n" + "\n".join(cycles)


def test_one_reset_on_file_load_and_unregister(addon, face_model_files, tmp_path):
    """Opening a file forgets what was derived from the old one (status, decode signatures,
    pending textures) and keeps the loaded models; unregister forgets everything."""
    import bpy

    from addon.core import registry, state, view
    from addon_helpers import add_face

    add_face(bpy, face_model_files["main"])
    path = str(tmp_path / "reset.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    state.faces.status["stale"] = ('WARNING', "from before the load")
    state.faces.signature["stale"] = ()
    state.textures.dirty["stale"] = None
    state.reports.bake = {"max_mm": 1.0}
    bpy.ops.wm.open_mainfile(filepath=path)
    assert not {"stale"} & (set(state.faces.status) | set(state.faces.signature) | set(state.textures.dirty))
    assert view.status(view.faces()[0]) == ('INFO', ""), "the reopened face decoded"
    assert registry.key(face_model_files["main"]) in registry.loaded_paths(), "a file load keeps the models"
    device = registry.device()
    addon.unregister()
    assert registry.loaded_paths() == [] and state.native.module is None and state.reports.bake is None
    assert registry.device() == device, "the device preference is not a cache"
    addon.register()
