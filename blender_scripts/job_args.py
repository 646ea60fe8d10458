"""What the headless Blender jobs share on their command line: their own arguments (after
Blender's `--` when run as `blender -b -P script.py -- …`) and the flags that pick the faces."""

import argparse
import sys
from pathlib import Path


def parser(doc, argv=None, model_required=True):
    """An argument parser for a job documented by `doc`, and the job's own arguments."""
    if argv is None:
        argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", required=model_required, type=Path, help="sdfm model file")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--identities", type=int, default=4, help="identities sampled from the identity latent space")
    p.add_argument("--identity-seed", type=int, default=0, help="seed of the first identity (then +1, +2, …)")
    return p, argv
