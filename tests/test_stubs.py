"""The .pyi stub of the native module matches the module signature by signature: the same
functions, classes and methods, each with the same parameter names in the same order and the
same defaults, keyword-only where the module's are (pyo3 records every function's text signature, which `inspect.signature` reads).
Its types are checked too: each class's attributes are the native class's, and what tiny real
runs return (every report, the model classes) has the annotated types, field by field."""

import ast
import inspect
import json
import math
from pathlib import Path

import pytest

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


# --- types: the stub's annotations against real values ------------------------------------------

def stub_classes():
    return {n.name: n for n in stub_tree().body if isinstance(n, ast.ClassDef)}


def stub_attributes(cls_node):
    """{name: annotation AST} of a stub class's annotated attributes."""
    return {a.target.id: a.annotation for a in cls_node.body if isinstance(a, ast.AnnAssign)}


def test_stub_attributes_are_the_native_class_attributes():
    """Every attribute a native class exposes (pyo3 getters) is annotated in its stub, and no
    stub attribute is missing from the class."""
    import sdfm

    mismatches = []
    for name, node in stub_classes().items():
        cls = getattr(sdfm._native, name)
        native = {a for a, v in vars(cls).items() if type(v).__name__ == "getset_descriptor" and not a.startswith("__")}
        stub = set(stub_attributes(node))
        if native != stub:
            mismatches.append(f"{name}: missing in stub {sorted(native - stub)}; stale in stub {sorted(stub - native)}")
    assert not mismatches, "\n".join(mismatches)


def conforms(value, annotation, classes, where, seen=None):
    """Problems of `value` against a stub annotation (int, float, str, bool, None, list[X],
    dict[str, X], tuple[...], X | Y, a stub class, npt.NDArray[np.<dtype>], object); a stub class
    is checked attribute by attribute. `seen` collects the stub classes met ("Name") and those
    only met as the items of an empty list ("Name?")."""
    import numpy as np

    seen = set() if seen is None else seen

    node = annotation
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        node = ast.parse(node.value, mode="eval").body
    if isinstance(node, ast.Constant) and node.value is None:
        return [] if value is None else [f"{where}: {value!r} is not None"]
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.BitOr):
        left, right = conforms(value, node.left, classes, where, seen), conforms(value, node.right, classes, where, seen)
        return [] if not left or not right else left + right
    if isinstance(node, ast.Name):
        plain = {"int": int, "float": float, "str": str, "bool": bool, "object": object}
        if node.id in plain:
            ok = isinstance(value, plain[node.id]) and not (node.id == "int" and isinstance(value, bool))
            return [] if ok else [f"{where}: {value!r} ({type(value).__name__}) is not {node.id}"]
        if node.id in classes:
            if type(value).__name__ != node.id:
                return [f"{where}: {type(value).__name__} is not {node.id}"]
            seen.add(node.id)
            return [p for attr, ann in stub_attributes(classes[node.id]).items()
                    for p in conforms(getattr(value, attr), ann, classes, f"{where}.{attr}", seen)]
    if isinstance(node, ast.Subscript):
        base = ast.unparse(node.value)
        args = node.slice.elts if isinstance(node.slice, ast.Tuple) else [node.slice]
        if base == "list":
            if not isinstance(value, list):
                return [f"{where}: {type(value).__name__} is not a list"]
            if not value and isinstance(args[0], ast.Name) and args[0].id in classes:
                seen.add(args[0].id + "?")
            return [p for i, v in enumerate(value) for p in conforms(v, args[0], classes, f"{where}[{i}]", seen)]
        if base == "dict":
            if not isinstance(value, dict):
                return [f"{where}: {type(value).__name__} is not a dict"]
            return [p for k, v in value.items() for p in conforms(k, args[0], classes, f"{where} key", seen) + conforms(v, args[1], classes, f"{where}[{k!r}]", seen)]
        if base == "tuple":
            if not isinstance(value, tuple) or len(value) != len(args):
                return [f"{where}: {value!r} is not a {len(args)}-tuple"]
            return [p for i, (v, a) in enumerate(zip(value, args)) for p in conforms(v, a, classes, f"{where}[{i}]", seen)]
        if base == "npt.NDArray":
            dtype = getattr(np, ast.unparse(args[0]).removeprefix("np."))
            ok = isinstance(value, np.ndarray) and value.dtype == dtype
            return [] if ok else [f"{where}: {type(value).__name__} {getattr(value, 'dtype', '')} is not an NDArray of {dtype.__name__}"]
    return [f"{where}: the checker does not know the annotation {ast.unparse(node)}"]


@pytest.fixture(scope="module")
def native_results(tmp_path_factory):
    """{native function or class name: a value it returned}, from tiny real runs: every report
    the binding returns, and the model classes."""
    import numpy as np

    import sdfm
    from addon_models import write_dataset
    from test_dataset import make_folder

    n = sdfm._native
    out = tmp_path_factory.mktemp("stub_types")
    data = write_dataset(out / "d.sdfmdata", subjects=4, n=10)
    config = json.dumps({"epochs": 1, "n_id": 4, "n_exp": 8, "decoder_widths": [16, 16], "batch_size": 8, "device": "cpu"})
    results = {"runtime_info": n.runtime_info(), "train_model": n.train_model(str(data), str(out / "m.sdfm"), config_json=config)}
    results["compare_linear"] = n.compare_linear(str(out / "m.sdfm"), str(data), device="cpu")
    make_folder(out / "folder")
    results["dataset_build"] = n.dataset_build(str(out / "folder"), str(out / "built.sdfmdata"), stabilize="rigid")
    results["dataset_info"] = n.dataset_info(str(out / "built.sdfmdata"))
    results["dataset_export"] = n.dataset_export(str(out / "built.sdfmdata"), str(out / "exported"))
    results["apps_train_landmarks"] = n.apps_train_landmarks(str(data), str(out / "m.sdfm"), out_path=str(out / "lm.safetensors"),
                                                           config_json=json.dumps({"training": {"epochs": 1}}), device="cpu")
    results["synth_generate"] = n.synth_generate(str(out / "synth"), subjects=2, vertices=500, texture_size=0, seed=1,
                                                 dynamic_subjects=1, frames_per_subject=3)
    model = n.FaceModel.load(str(out / "m.sdfm"), device="cpu")
    results["FaceModel"] = model
    results["FaceDecoder"] = model.face(model.sample_identity(0))
    uv = np.stack(np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8)), -1).reshape(-1, 2).astype(np.float32)
    idx = np.arange(64).reshape(8, 8)
    tris = np.concatenate([np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()], 1),
                           np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1)]).astype(np.int32)
    albedos = np.full((2, 64, 3), 0.5, np.float32)
    textures = np.stack([n.rasterize_albedo(a, uv, tris, tris, size=32)[0] for a in albedos])
    albedo_config = {"generator": {"base_channels": 4, "max_channels": 8, "downsamplings": 2, "residual_blocks": 1},
                     "discriminator": {"base_channels": 4, "max_channels": 8, "layers": 2}, "low_res": 8, "crop": 16, "steps": 1}
    results["train_albedo"] = n.train_albedo(albedos, textures, uv, tris, tris, out=str(out / "sr.safetensors"),
                                             config_json=json.dumps(albedo_config), device="cpu")
    results["SuperResolver"] = n.SuperResolver(str(out / "sr.safetensors"), device="cpu")
    return results


def test_every_report_and_class_has_the_stub_types(native_results):
    """What the native functions return is what their stubs annotate, field by field down every
    report; every stub class is met at least once, directly or inside a report (a class this
    machine only meets as an empty list, such as doctor's problems where nothing is missing,
    counts as met)."""
    classes = stub_classes()
    functions = {n.name: n for n in stub_tree().body if isinstance(n, ast.FunctionDef)}
    problems, seen = [], set()
    for name, value in native_results.items():
        annotation = functions[name].returns if name in functions else ast.Name(name)
        problems += conforms(value, annotation, classes, name, seen)
    assert not problems, "\n".join(problems)
    met = {n.rstrip("?") for n in seen}
    assert met == set(classes), f"no value of {sorted(set(classes) - met)} was checked: add one to native_results"


def test_a_report_dict_has_the_attributes_names(native_results):
    """`to_dict()` (the report's JSON) has the same keys as its attributes, all the way down."""
    classes = stub_classes()

    def check(value, plain, where):
        if type(value).__name__ in classes:
            attrs = stub_attributes(classes[type(value).__name__])
            assert set(plain) == set(attrs), f"{where}: dict {sorted(plain)} != attributes {sorted(attrs)}"
            for a in attrs:
                check(getattr(value, a), plain[a], f"{where}.{a}")
        elif isinstance(value, list):
            for i, (v, p) in enumerate(zip(value, plain)):
                check(v, p, f"{where}[{i}]")
        elif isinstance(value, float):
            # f32 fields print shorter in JSON than as a double; JSON writes NaN as null.
            ok = (plain is None and math.isnan(value)) or (plain is not None and (math.isclose(value, plain, rel_tol=1e-6) or value == plain))
            assert ok, f"{where}: {value!r} != {plain!r}"
        else:
            assert value == plain, f"{where}: {value!r} != {plain!r}"

    for name, value in native_results.items():
        for v in value if isinstance(value, list) else [value]:
            if hasattr(v, "to_dict"):
                check(v, v.to_dict(), name)
