"""What the environment accepts as one step's actions: a dict ``{agent: (3,) array of real numbers}``.

:func:`validate_actions` turns such a dict into one ``(n_agents, 3)`` float64 array or raises an
:class:`ActionError` (a ``TypeError`` and a ``ValueError``) naming the agent and the problem; strings, booleans,
complex numbers and objects are refused (a real number is a Python ``int`` / ``float``, or a numpy
integer or floating value or array). Finiteness is left to the caller (the environment reports
NaN and inf itself).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["ActionError", "validate_actions", "ACTION_FORMAT"]

ACTION_FORMAT = "a dict {agent name: (3,) array of real numbers in [-1, 1]}"
"""How the expected actions are described in messages."""

_REAL_KINDS = frozenset("fiu")


class ActionError(TypeError, ValueError):
    """Actions that are not :data:`ACTION_FORMAT` (both a ``TypeError`` and a ``ValueError``)."""


def _is_real_scalar(x: Any) -> bool:
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _one_action(agent: str, a: Any) -> np.ndarray:
    """The action of ``agent`` as a (3,) float64 array (see the module docstring)."""
    if isinstance(a, np.ndarray):
        arr = a
    elif isinstance(a, (list, tuple)):
        bad = [x for x in np.asarray(a, dtype=object).ravel() if not _is_real_scalar(x)]
        if bad:
            raise ActionError(
                f"step(): action of {agent!r} must hold real numbers, got {type(bad[0]).__name__} {bad[0]!r}"
            )
        arr = np.asarray(a, dtype=np.float64)
    elif hasattr(a, "__array__") and not isinstance(a, (str, bytes)):
        arr = np.asarray(a)
    else:
        raise ActionError(f"step(): action of {agent!r} must be a (3,) array of real numbers, got {type(a).__name__}")
    if arr.dtype.kind not in _REAL_KINDS:
        raise ActionError(f"step(): action of {agent!r} must hold real numbers, got an array of dtype {arr.dtype}")
    if arr.size != 3:
        raise ActionError(f"step(): action of {agent!r} must have 3 values, got shape {arr.shape}")
    return arr.reshape(3)


def validate_actions(actions: Any, agents: Sequence[str]) -> np.ndarray:
    """One step's actions for ``agents`` (in that order) as a ``(len(agents), 3)`` float64 array.

    Raises:
        ActionError: ``actions`` is not a mapping; an action is not an array of real numbers; an
            agent has no action; an action has not 3 values; an action is given for an agent
            that is not in ``agents``.
    """
    if not isinstance(actions, (dict, Mapping)):
        raise ActionError(f"step(): actions must be {ACTION_FORMAT}; got {type(actions).__name__}")
    out = np.empty((len(agents), 3))
    for k, agent in enumerate(agents):
        try:
            a = actions[agent]
        except KeyError:
            raise ActionError(f"step(): no action for live agent {agent!r} (actions must be {ACTION_FORMAT})") from None
        if type(a) is np.ndarray and a.shape == (3,) and a.dtype.kind in _REAL_KINDS:
            out[k] = a  # the common case, checked without a call
        else:
            out[k] = _one_action(agent, a)
    if len(actions) != len(agents):
        extra = sorted((str(a) for a in actions if a not in set(agents)))
        raise ActionError(f"step(): actions for unknown or finished agent(s) {extra}")
    return out
