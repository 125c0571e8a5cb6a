"""A YAML safe loader that reads exponent floats without a dot (``1e3``, ``-2E-4``) as
numbers, as YAML 1.2 and JSON do (PyYAML follows YAML 1.1 and reads them as strings,
which a schema refusing strings for numbers would then reject)."""

from __future__ import annotations

import re

import yaml

_EXPONENT_FLOAT = re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class NumberLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` + YAML 1.2 exponent floats."""


NumberLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789"))


def load_scalar(text: str) -> object:
    """One YAML value (a scalar or a flow collection) read with :class:`NumberLoader`."""
    return yaml.load(text, Loader=NumberLoader)
