"""Results computed once per live object: the package's one memo of work keyed by an object.

A :class:`Memo` holds what a function computed from an object (a model's
derivation, its inner loop, a derivation's proofs) for as long as that object
lives, and not a moment longer:

* **Once per live key.** ``memo.get(key, compute, extra)`` calls ``compute()``
  the first time for that ``key`` object (by identity, never by equality) and
  the hashable ``extra`` arguments, and returns the same result afterwards.
* **Freed with the key.** The results live in the key itself, in one private
  entry of its ``__dict__`` (as :func:`functools.cached_property` keeps its
  value), so the memo holds no reference to a key: when the key is collected
  its results go with it. A result may refer back to its key (an inner loop
  holds its model): that is a cycle the garbage collector frees, where a
  table keyed by weak references would keep such a key alive for ever.
* **No identity reuse.** Nothing is keyed by ``id()``: a new object at a dead
  one's address starts empty. The entry knows its owner through a weak
  reference, so a shallow copy of a key (which shares its ``__dict__``
  entries) starts empty too, and a pickled, copied or deep-copied key carries
  no results.
* **Thread-safe.** Threads asking for the same result at once wait for one
  computation (one lock per key and result); different keys, or different
  results of one key, compute in parallel. A ``compute()`` that raises stores
  nothing, so the next call computes again.

A key holds results when it has a ``__dict__`` and weak references, as
instances of ordinary classes and dataclasses, frozen ones included, do. For
an object without them (a ``@dataclass(slots=True)``, a string) ``compute()``
runs on every call: the same result, only not kept, and whatever ``compute``
says of such an object (a type error of its own) reaches the caller unchanged.

Examples
--------
>>> class Key:
...     n = 12
>>> squares = Memo("squares")
>>> key = Key()
>>> squares.get(key, lambda: key.n ** 2)
144
>>> squares.get(key, lambda: "not called")
144
>>> squares.get(key, lambda: key.n ** 3, extra=(3,))
1728
"""

from __future__ import annotations

import threading
import weakref

__all__ = ["Memo", "pickled_state"]

#: The name of the one entry a key's ``__dict__`` gets, shared by every :class:`Memo`.
ENTRY = "_flatdesign_memo"

_MISSING = object()
_ENTRY_LOCK = threading.Lock()  # held only to attach or replace an entry, never while computing


class _Entry:
    """The results of one key: ``{(memo, extra): result}``, the owner's weak reference and the locks."""

    __slots__ = ("owner", "results", "locks", "lock")

    def __init__(self, owner=None):
        self.owner = owner
        self.results = {}
        self.locks = {}
        self.lock = threading.Lock()

    def __reduce__(self):
        # Pickled, copied or deep-copied with its key: the copy starts empty (and ownerless, so replaced).
        return (_Entry, ())


def _entry(key) -> _Entry | None:
    """The :class:`_Entry` of ``key``, attached on first use; None if ``key`` cannot hold one."""
    try:
        state = object.__getattribute__(key, "__dict__")
    except AttributeError:
        return None
    if not isinstance(state, dict):  # a class's mappingproxy
        return None
    entry = state.get(ENTRY)
    if entry is not None and entry.owner is not None and entry.owner() is key:
        return entry
    try:
        owner = weakref.ref(key)
    except TypeError:
        return None
    with _ENTRY_LOCK:
        entry = state.get(ENTRY)
        if entry is None or entry.owner is None or entry.owner() is not key:
            entry = state[ENTRY] = _Entry(owner)
    return entry


class Memo:
    """One kind of result, computed once per live key object (see the module docstring).

    Parameters
    ----------
    name : str
        What the results are, for ``repr``.
    """

    __slots__ = ("name",)

    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return f"Memo({self.name!r})"

    def get(self, key, compute, extra: tuple = ()):
        """``compute()``'s result for ``key`` and ``extra``, computed on the first call only.

        Parameters
        ----------
        key : object
            The object the result belongs to, by identity.
        compute : callable
            ``() -> result``; called at most once per live ``key`` and ``extra``
            (again only after a call that raised).
        extra : tuple, optional
            Hashable arguments the result also depends on (a sample time, a
            number of steps).

        Returns
        -------
        object
            The stored result.

        """
        entry = _entry(key)
        if entry is None:
            return compute()
        slot = (self, extra)
        result = entry.results.get(slot, _MISSING)
        if result is not _MISSING:
            return result
        with entry.lock:
            lock = entry.locks.setdefault(slot, threading.RLock())
        with lock:
            result = entry.results.get(slot, _MISSING)
            if result is _MISSING:
                result = entry.results[slot] = compute()
        return result


def pickled_state(key) -> dict:
    """``key.__dict__`` without its results: a ``__getstate__`` for a key class whose pickle is compared.

    A pickled key carries no results anyway; this also leaves no trace of the
    memo in the bytes, so they are the same whether or not a result was stored.
    """
    return {name: value for name, value in vars(key).items() if name != ENTRY}
