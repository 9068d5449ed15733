"""The designed parts' builder (data/parts/make_parts.py) loaded as a module for the tests."""

import importlib.util
import sys
from pathlib import Path

PARTS = Path(__file__).resolve().parents[1] / "data" / "parts"


def _load_make_parts():
    spec = importlib.util.spec_from_file_location("scanplan_make_parts", PARTS / "make_parts.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


make_parts = _load_make_parts()
