"""A YAML safe loader that reads exponent floats without a dot (``1e3``, ``-2E-4``) as
numbers, as YAML 1.2 and JSON do (PyYAML follows YAML 1.1 and reads them as strings,
which a schema refusing strings for numbers would then reject), and refuses integers
longer than :data:`MAX_INT_DIGITS` digits with a marked error (Python would raise a
plain ValueError past 4300 digits, after converting in quadratic time)."""

from __future__ import annotations

import re

import yaml

_EXPONENT_FLOAT = re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


MAX_INT_DIGITS = 100
"""Longest integer literal read (a seed has 20 digits)."""


class NumberLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` + YAML 1.2 exponent floats + bounded integers."""

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        text = str(node.value)
        if len(text) > MAX_INT_DIGITS:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"an integer of {len(text)} characters (at most {MAX_INT_DIGITS} digits)",
                node.start_mark,
            )
        return super().construct_yaml_int(node)


NumberLoader.add_constructor("tag:yaml.org,2002:int", NumberLoader.construct_yaml_int)


NumberLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789"))


def load_scalar(text: str) -> object:
    """One YAML value (a scalar or a flow collection) read with :class:`NumberLoader`."""
    return yaml.load(text, Loader=NumberLoader)
