"""Library errors as the CLI user typed them: the library names its fields, the verbs have flags.

``EvalSpec.num_targets must be in 1..5`` -> ``--num-targets must be in 1..5``, and an error that
starts with a plain argument name (``max_episodes must be >= 1``) -> ``--max-episodes must ...``.
Only names that are flags of the verb are rewritten; any other field keeps its library name.
"""

from __future__ import annotations

import dataclasses
import re


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def field_to_flag(message: str, owner: str, flags: set[str] | None = None) -> str:
    """``<owner>.<field>`` -> ``--<field>`` (every field, or only those in ``flags``)."""

    def sub(m: re.Match) -> str:
        return _flag(m.group(1)) if flags is None or m.group(1) in flags else m.group(0)

    return re.sub(rf"\b{owner}\.([a-z_]+)", sub, message)


def as_flags(message: str, flag_classes: tuple = (), owners: tuple[str, ...] = ()) -> str:
    """A library error in the words of the verb whose flags are the fields of ``flag_classes``
    (its Args and any dataclass nested in it without a prefix)."""
    flags = {f.name for cls in flag_classes for f in dataclasses.fields(cls)}
    for owner in owners:
        message = field_to_flag(message, owner, flags)
    m = re.match(r"([a-z_]+)(?=[ :])", message)
    if m and m.group(1) in flags:
        message = _flag(m.group(1)) + message[m.end() :]
    return message


class FlagErrors:
    """``with FlagErrors(Args, "FlowPolicyConfig"):`` re-raises a library ValueError in flags
    (dataclass arguments give the flag names, strings the library classes whose fields they are)."""

    def __init__(self, *sources):
        self.flag_classes = tuple(s for s in sources if not isinstance(s, str))
        self.owners = tuple(s for s in sources if isinstance(s, str))

    def __enter__(self):
        return self

    def __exit__(self, kind, exc, tb):
        if kind is not None and issubclass(kind, ValueError) and type(exc) is ValueError:
            raise ValueError(as_flags(str(exc), self.flag_classes, self.owners)) from None
        return False
