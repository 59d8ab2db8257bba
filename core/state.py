"""State dicts: what an object's learning has changed, as flat data (checkpoints, resuming).

A class lists the attributes that hold its mutable state in ``_state``; ``Stateful`` gathers the
lists along the class's MRO, so a subclass names only what it adds. Everything else (networks'
shapes, phi, the plant, the parameters of the table) is rebuilt from the run's config, and
``load_state_dict`` pours the saved state into a freshly built object. The state dict is flat:
``{key: np.ndarray | JSON value}``, keys dotted for the parts of a part, e.g. ``db.x``.

One attribute ``k``, by the kind of its value:

=======================================  ====================================================
a network (``FlatParams``)               ``k``: its flat float64 weights; loaded by ``set_flat``
a torch tensor                           ``k``: an array; copied into the tensor (same shape)
a numpy ``Generator``                    ``k``: ``bit_generator.state`` (a JSON dict)
a part with ``state_dict`` (``D``, ...)  ``k.<key>``: the part's own state dict
a numpy array                            ``k``: the array (same dtype; its length may differ)
None, bool, int, float, a dict of such   ``k``: the JSON value
a record (``@record``: ``Transition``)   ``k``: its type's name; ``k.<field>``: each field
a tuple                                  ``k``: ``"tuple"``; ``k.0``, ``k.1``, ...: its items
=======================================  ====================================================

Loading is strict: a missing key, a key left over, an array of another shape or dtype (a
network of another size) raises ValueError naming the key. A record's type comes from the
registry below, never from a name in the data that could import or run anything.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import numpy as np
import torch

from irl.core.approximators import FlatParams

RECORDS: dict[str, type] = {}  # the dataclasses a state may hold, by name


def record(cls: type) -> type:
    """Class decorator: a dataclass that may be part of a state (encoded field by field)."""
    RECORDS[cls.__name__] = cls
    return cls


class Stateful:
    """``state_dict()`` / ``load_state_dict(state)`` over the attributes listed in ``_state``
    by this class and its bases."""

    _state: tuple[str, ...] = ()

    def state_names(self) -> list[str]:
        names: list[str] = []
        for klass in reversed(type(self).__mro__):
            names += [n for n in klass.__dict__.get("_state", ()) if n not in names]
        return names

    def state_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in self.state_names():
            _put(out, name, getattr(self, name))
        return out

    def load_state_dict(self, state: dict[str, Any]) -> None:
        left = set(state)
        for name in self.state_names():
            setattr(self, name, _take(state, name, getattr(self, name), left))
        if left:
            raise ValueError(f"state keys this {type(self).__name__} does not have: "
                             f"{', '.join(sorted(left)[:5])}")


def _put(out: dict[str, Any], k: str, v: Any) -> None:
    if isinstance(v, FlatParams):
        out[k] = v.get_flat()
    elif isinstance(v, torch.Tensor):
        out[k] = v.detach().numpy().copy()
    elif isinstance(v, np.random.Generator):
        out[k] = v.bit_generator.state
    elif hasattr(v, "state_dict"):
        out.update({f"{k}.{kk}": vv for kk, vv in v.state_dict().items()})
    elif isinstance(v, np.ndarray):
        out[k] = v.copy()
    elif dataclasses.is_dataclass(v) and type(v).__name__ in RECORDS:
        out[k] = type(v).__name__
        for f in dataclasses.fields(v):
            _put(out, f"{k}.{f.name}", getattr(v, f.name))
    elif isinstance(v, tuple):
        out[k] = "tuple"
        for i, item in enumerate(v):
            _put(out, f"{k}.{i}", item)
    elif isinstance(v, str) and (v == "tuple" or v in RECORDS):
        raise TypeError(f"state {k}: the string {v!r} would read back as a type tag")
    else:
        out[k] = _json(v, k)


def _json(v: Any, k: str) -> Any:
    """v as a plain JSON value (numpy scalars as Python's), or TypeError."""
    if v is None or isinstance(v, str):
        return v
    if isinstance(v, bool | np.bool_):
        return bool(v)
    if isinstance(v, int | np.integer):
        return int(v)
    if isinstance(v, float | np.floating):
        return float(v)
    if isinstance(v, dict):
        return {str(kk): _json(vv, k) for kk, vv in v.items()}
    if isinstance(v, list):
        return [_json(vv, k) for vv in v]
    raise TypeError(f"state {k}: a {type(v).__name__} is not data a state dict can hold")


def _take(state: dict[str, Any], k: str, cur: Any, left: set[str]) -> Any:
    """The value of attribute k from ``state``, restored into ``cur`` (the freshly built
    object's value) where it lives in place; the keys used are removed from ``left``."""
    if hasattr(cur, "state_dict"):
        prefix = k + "."
        sub = {kk[len(prefix):]: v for kk, v in state.items() if kk.startswith(prefix)}
        left -= {prefix + kk for kk in sub}
        cur.load_state_dict(sub)
        return cur
    v = _pop(state, k, left)
    if isinstance(cur, FlatParams | torch.Tensor):
        shape = (cur.n_params,) if isinstance(cur, FlatParams) else tuple(cur.shape)
        if not isinstance(v, np.ndarray) or v.dtype != np.float64 or v.shape != shape:
            got = v.shape if isinstance(v, np.ndarray) else type(v).__name__
            raise ValueError(f"state {k}: {got} numbers where this algorithm has {shape} "
                             f"(a network of another size?)")
        if isinstance(cur, FlatParams):
            cur.set_flat(v)
        else:
            cur.copy_(torch.from_numpy(v))
        return cur
    if isinstance(cur, np.random.Generator):
        if not isinstance(v, dict):
            raise ValueError(f"state {k}: not a generator state")
        cur.bit_generator.state = v
        return cur
    if isinstance(cur, np.ndarray):
        if not isinstance(v, np.ndarray) or v.dtype != cur.dtype or v.shape[1:] != cur.shape[1:]:
            raise ValueError(f"state {k}: not an array of {cur.dtype} rows of {cur.shape[1:]}")
        return v.copy()
    out = _value(state, k, v, left)
    if cur is not None and type(out) is not type(cur) and not (
            isinstance(cur, float) and type(out) is int):
        raise ValueError(f"state {k}: a {type(out).__name__} where this algorithm has a "
                         f"{type(cur).__name__}")
    return float(out) if isinstance(cur, float) else out


def _pop(state: dict[str, Any], k: str, left: set[str]) -> Any:
    if k not in state:
        raise ValueError(f"state {k} is missing")
    left.discard(k)
    return state[k]


def _value(state: dict[str, Any], k: str, v: Any, left: set[str]) -> Any:
    """A value held by value: a record or a tuple from its tag and its keys, else v itself."""
    if isinstance(v, str) and v in RECORDS:
        cls = RECORDS[v]
        return cls(**{f.name: _value(state, f"{k}.{f.name}", _pop(state, f"{k}.{f.name}", left),
                                     left) for f in dataclasses.fields(cls)})
    if isinstance(v, str) and v == "tuple":
        items: list[Any] = []
        while (ki := f"{k}.{len(items)}") in state:
            items.append(_value(state, ki, _pop(state, ki, left), left))
        return tuple(items)
    return copy.deepcopy(v)  # arrays, dicts: never shared with the state
