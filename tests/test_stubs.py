"""The .pyi stub of the native module matches the module signature by signature: the same
functions, classes and methods, each with the same parameter names in the same order and the
same defaults, keyword-only where the module's are (pyo3 records every function's text signature, which `inspect.signature` reads)."""

import ast
import inspect
from pathlib import Path

STUB = Path(__file__).resolve().parent.parent / "native/python/python/sdfm/_native.pyi"


def stub_tree():
    return ast.parse(STUB.read_text())


KEYWORD_ONLY = inspect.Parameter.KEYWORD_ONLY


def stub_params(fn):
    """[(name, default or inspect.Parameter.empty, keyword-only)] of a stub function, without self."""
    args = fn.args
    positional = args.posonlyargs + args.args
    defaults = [inspect.Parameter.empty] * (len(positional) - len(args.defaults)) + [ast.literal_eval(d) for d in args.defaults]
    params = [(a.arg, d, False) for a, d in zip(positional, defaults)]
    params += [(a.arg, inspect.Parameter.empty if d is None else ast.literal_eval(d), True)
               for a, d in zip(args.kwonlyargs, args.kw_defaults)]
    return [p for p in params if p[0] not in ("self", "cls")]


def native_params(obj, stub):
    """The native parameters; where pyo3 wrote a default as `...` (it does for negative numbers),
    the stub's value stands, as long as both have a default."""
    stub_defaults = {name: default for name, default, _ in stub}
    out = []
    for p in inspect.signature(obj).parameters.values():
        if p.name in ("self", "cls"):
            continue
        default = p.default
        if default is Ellipsis and stub_defaults.get(p.name, inspect.Parameter.empty) is not inspect.Parameter.empty:
            default = stub_defaults[p.name]
        out.append((p.name, default, p.kind == KEYWORD_ONLY))
    return out


def test_stub_lists_each_name_once_and_exactly_the_module_exports():
    import sdfm

    names = [n.name for n in stub_tree().body if isinstance(n, (ast.FunctionDef, ast.ClassDef))]
    repeated = sorted({n for n in names if names.count(n) > 1})
    assert not repeated, f"stub defines these more than once: {repeated}"
    exported = {n for n in dir(sdfm._native) if not n.startswith("__") and callable(getattr(sdfm._native, n))}
    assert set(names) == exported, f"missing in stub: {exported - set(names)}; stale in stub: {set(names) - exported}"


def test_every_stub_signature_is_the_native_one():
    import sdfm

    mismatches = []
    for node in stub_tree().body:
        if isinstance(node, ast.FunctionDef):
            pairs = [(node.name, node, getattr(sdfm._native, node.name))]
        elif isinstance(node, ast.ClassDef):
            cls = getattr(sdfm._native, node.name)
            pairs = [(f"{node.name}.{m.name}", m, cls if m.name == "__init__" else getattr(cls, m.name, None))
                     for m in node.body if isinstance(m, ast.FunctionDef)]
        else:
            continue
        for name, stub_fn, native in pairs:
            if native is None:
                mismatches.append(f"{name}: in the stub, not in the module")
                continue
            want = stub_params(stub_fn)
            got = native_params(native, want)
            if want != got:
                mismatches.append(f"{name}: stub {want} != native {got}")
    assert not mismatches, "\n".join(mismatches)


def test_wrappers_pass_options_by_keyword():
    """No native function takes more than five positional parameters: options are keyword-only,
    so a wrapper cannot pass them in the wrong order (a wrapper once passed 13 positionally)."""
    too_long = []
    for node in stub_tree().body:
        fns = [node] if isinstance(node, ast.FunctionDef) else [m for m in getattr(node, "body", []) if isinstance(m, ast.FunctionDef)]
        for fn in fns:
            positional = [n for n, _, kw_only in stub_params(fn) if not kw_only]
            if len(positional) > 5:
                too_long.append(f"{fn.name}: {positional}")
    assert not too_long, "\n".join(too_long)


def test_public_python_api_is_annotated():
    """sdfm ships py.typed: every public function and method of its public modules annotates
    each parameter and its return."""
    import importlib

    missing = []
    for name in ("sdfm", "sdfm.model", "sdfm.dataset", "sdfm.apps", "sdfm.synth", "sdfm.texture", "sdfm.usd", "sdfm.bench"):
        module = importlib.import_module(name)
        for attr in getattr(module, "__all__", ()):
            obj = getattr(module, attr)
            if inspect.isfunction(obj):
                fns = [(attr, obj)]
            elif inspect.isclass(obj):
                fns = [(f"{attr}.{m}", f) for m, f in vars(obj).items()
                       if (inspect.isfunction(f) or isinstance(f, (classmethod, property)))
                       and (not m.startswith("_") or m == "__init__")]
            else:
                continue
            for label, fn in fns:
                fn = fn.fget if isinstance(fn, property) else getattr(fn, "__func__", fn)
                sig = inspect.signature(fn)
                bare = [p for p in sig.parameters if p not in ("self", "cls") and sig.parameters[p].annotation is inspect.Parameter.empty]
                if bare or sig.return_annotation is inspect.Signature.empty:
                    missing.append(f"{name}.{label}: {bare or 'return'}")
    assert not missing, "\n".join(missing)
