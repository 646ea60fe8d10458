"""``python -m sdfm doctor``: the Python side's view of the installation."""

import importlib.util
import sys


def main(argv):
    if argv[:1] != ["doctor"]:
        print("usage: python -m sdfm doctor", file=sys.stderr)
        return 2
    import sdfm

    info = sdfm.doctor()
    for key in ("sdfm_version", "torch_version", "torch_version_loaded", "libtorch_loaded", "cuda_library",
                "cuda_reason", "cuda_available", "cuda_devices", "auto_device", "threads"):
        print(f"{key}: {info[key]}")
    problems = list(info["problems"])
    for module, fix in (("bpy", "pip install bpy==5.0.1 (or run inside Blender)"),
                        ("pxr", "pip install usd-core"),):
        if importlib.util.find_spec(module) is None:
            problems.append({"what": f"Python module {module} not found", "fix": fix})
    for p in problems:
        print(f"missing: {p['what']}\n  fix: {p['fix']}")
    if not problems:
        print("nothing missing")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
