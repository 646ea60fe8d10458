"""The built-in head: the model the extension zip ships in its own folder (models/, put there by
scripts/build_extension.py from scripts/builtin_head.py's cache; docs/builtin-head.md). Adding it
loads that file: no training, no file to find."""

import os

# The add-on package's folder (this file is core/builtin_head.py inside it).
ADDON_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# SDFM_BUILTIN_HEAD_DIR: another folder holding the two files, for an add-on run from the source
# tree (the demo points it at scripts/builtin_head.py's cache) or a head kept on a shared drive.
MODEL_DIR = os.environ.get("SDFM_BUILTIN_HEAD_DIR") or os.path.join(ADDON_DIR, "models")
MODEL_NAME = "builtin-head.sdfm"
COMPANION_NAME = "builtin-head.sr.safetensors"  # what `sdfm model pack` names its companion
FACE_NAME = "Built-in Head"


class NotShipped(FileNotFoundError):
    """The extension was built without the built-in head."""


def model_path():
    return os.path.join(MODEL_DIR, MODEL_NAME)


def companion_path():
    """The super-resolution companion's path, or "" where it is not shipped."""
    path = os.path.join(MODEL_DIR, COMPANION_NAME)
    return path if os.path.isfile(path) else ""


def is_shipped():
    return os.path.isfile(model_path())


def moved(path, name):
    """This extension's shipped file `name` where `path` names a built-in head's file (…/models/
    `name`) that is not there: the .blend was saved where the extension lived elsewhere (another
    machine, user folder or reinstall); None otherwise."""
    if not path or os.path.basename(path) != name or os.path.basename(os.path.dirname(path)) != "models" or os.path.isfile(path):
        return None
    shipped = os.path.join(MODEL_DIR, name)
    return shipped if os.path.isfile(shipped) else None


def rebind(props):
    """Points the face's (or scene's) model and super-resolution paths at this extension's
    built-in head where they name one that moved; True when anything changed."""
    changed = False
    for attr, name in (("model_path", MODEL_NAME), ("sr_path", COMPANION_NAME)):
        new = moved(getattr(props, attr, ""), name)
        if new:
            setattr(props, attr, new)
            changed = True
    return changed


def require():
    """The shipped model's path; NotShipped saying what to do where it is not there."""
    path = model_path()
    if not os.path.isfile(path):
        raise NotShipped(f"this sdfm extension has no built-in head ({MODEL_NAME} is not in {MODEL_DIR}): "
                         "the zip was built without it. Rebuild it with `bash scripts/build_extension.sh` "
                         "(it trains the head once, or takes it from its cache), or use Load Model or "
                         "Add Demo Face")
    return path
