"""The database D of fives <x, u, r, x', phi> (Table 5.1, step 3), plus terminal flag and trial.

Contiguous growable numpy arrays, float32 for the continuous fields: a cart-pole transition
takes 4*4 + 4 + 4 + 4*4 + 4 + 1 + 4 = 49 bytes. ``logphi`` stores ln phi_t rather than phi_t:
the density of an unlikely action underflows float32 long before its logarithm does.

``max_len = n`` bounds D to the n most recent fives (SIRAWC, Table 6.1 step 3: "remove from the
database all events up to the step t - n"): the arrays grow to n slots and then form a ring, the
newest five overwriting the oldest in place, so they stay contiguous and nothing is shifted.
``state_dict`` is the held fives and that ring's place (``_n``, ``_oldest``, capacity), for a
checkpoint.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Batch(NamedTuple):
    x: np.ndarray
    u: np.ndarray
    r: np.ndarray
    x_next: np.ndarray
    logphi: np.ndarray
    terminal: np.ndarray
    trial: np.ndarray


class TransitionDatabase:
    _FIELDS = ("x", "u", "r", "x_next", "logphi", "terminal", "trial")

    def __init__(
        self, state_dim: int, action_dim: int, capacity: int = 1024, max_len: int | None = None
    ) -> None:
        if max_len is not None and max_len < 1:
            raise ValueError("max_len must be at least 1")
        self.state_dim, self.action_dim = state_dim, action_dim
        self.max_len = max_len
        self._n = 0  # fives held
        self._oldest = 0  # once a bounded database is full: the slot the next five overwrites
        self._alloc(capacity if max_len is None else min(capacity, max_len))

    def _alloc(self, capacity: int) -> None:
        shapes = {
            "x": ((capacity, self.state_dim), np.float32),
            "u": ((capacity, self.action_dim), np.float32),
            "r": ((capacity,), np.float32),
            "x_next": ((capacity, self.state_dim), np.float32),
            "logphi": ((capacity,), np.float32),
            "terminal": ((capacity,), np.bool_),
            "trial": ((capacity,), np.int32),
        }
        for name, (shape, dtype) in shapes.items():
            new = np.zeros(shape, dtype=dtype)
            old = getattr(self, "_" + name, None)
            if old is not None:
                new[: self._n] = old[: self._n]
            setattr(self, "_" + name, new)
        self.capacity = capacity

    def append(self, x, u, r: float, x_next, logphi: float, terminal: bool, trial: int) -> int:
        """Store one transition; returns its index (slot)."""
        full = self._n == self.capacity
        if full and (self.max_len is None or self.capacity < self.max_len):
            grown = 2 * self.capacity
            self._alloc(grown if self.max_len is None else min(grown, self.max_len))
            full = False
        i = self._oldest if full else self._n  # full at max_len: the oldest five goes
        self._x[i] = x
        self._u[i] = u
        self._r[i] = r
        self._x_next[i] = x_next
        self._logphi[i] = logphi
        self._terminal[i] = terminal
        self._trial[i] = trial
        if full:
            self._oldest = (i + 1) % self.capacity
        else:
            self._n += 1
        return i

    def __len__(self) -> int:
        return self._n

    def gather(self, idx: np.ndarray) -> Batch:
        return Batch(*(getattr(self, "_" + f)[idx] for f in self._FIELDS))

    def view(self) -> Batch:
        """All stored transitions (views, no copy), in slot order: oldest first until a bounded
        database wraps, then rotated by the ring."""
        return Batch(*(getattr(self, "_" + f)[: self._n] for f in self._FIELDS))

    def state_dict(self) -> dict:
        """The fives held (slots 0.._n-1, as stored) and the ring's place: arrays and ints."""
        out: dict = {f: getattr(self, "_" + f)[: self._n].copy() for f in self._FIELDS}
        out.update(n=self._n, oldest=self._oldest, capacity=self.capacity, max_len=self.max_len)
        return out

    def load_state_dict(self, state: dict) -> None:
        """Take the fives and ring of ``state_dict``. This database's bound (the run's n2) may
        differ only while the saved one had not wrapped and still fits: a wrapped ring keeps
        the slots, and so the order, of its own bound."""
        ring = ("n", "oldest", "capacity", "max_len")
        if set(state) != {*self._FIELDS, *ring}:
            raise ValueError(f"state db: keys {sorted(state)} are not a database's")
        n, oldest, capacity, max_len = (state[k] for k in ring)
        if not all(type(v) is int for v in (n, oldest, capacity)) or \
                not (0 <= n <= capacity and 0 <= oldest < max(capacity, 1)):
            raise ValueError("state db: not a database's ring (n, oldest, capacity)")
        if (oldest and max_len != self.max_len) or (self.max_len is not None and n > self.max_len):
            raise ValueError(f"state db: {n} fives kept at most {max_len} cannot continue in a "
                             f"database kept at most {self.max_len} (n2)")
        rows = {"x": (self.state_dim,), "u": (self.action_dim,), "x_next": (self.state_dim,)}
        for f in self._FIELDS:
            v, dtype = state[f], getattr(self, "_" + f).dtype
            if not isinstance(v, np.ndarray) or v.dtype != dtype or \
                    v.shape != (n, *rows.get(f, ())):
                raise ValueError(f"state db.{f}: not {n} rows of {dtype} {rows.get(f, ())} "
                                 f"(another plant or algorithm?)")
        self._n = 0
        self._alloc(capacity if self.max_len is None else min(capacity, self.max_len))
        for f in self._FIELDS:
            getattr(self, "_" + f)[:n] = state[f]
        self._n, self._oldest = n, oldest

    @property
    def bytes_per_transition(self) -> int:
        return sum(getattr(self, "_" + f)[0:1].nbytes for f in self._FIELDS)

    @property
    def nbytes_used(self) -> int:
        return self._n * self.bytes_per_transition
