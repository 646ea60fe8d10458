"""The .pyi stub of the native module lists exactly the functions the module exports."""

import ast
from pathlib import Path

STUB = Path(__file__).resolve().parent.parent / "native/python/python/sdfm/_native.pyi"


def test_stub_matches_native_module():
    import sdfm

    tree = ast.parse(STUB.read_text())
    stubbed = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    exported = {n for n in dir(sdfm._native) if not n.startswith("__") and callable(getattr(sdfm._native, n))}
    assert stubbed == exported, f"missing in stub: {exported - stubbed}; stale in stub: {stubbed - exported}"
