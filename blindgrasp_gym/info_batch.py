"""Batching step infos through a fixed layout in one shared block, with Gymnasium's result.

Gymnasium's vector envs stack the ``info`` dicts of their sub-envs key by key
(``VectorEnv._add_info``: for every key a batched array and a ``_key`` mask, recursively for
nested dicts, an object array for values that are not numbers). An env whose info has the same
keys and types at every step can do better: :class:`InfoLayout` gives every numeric entry
(an array of fixed dtype and shape, or a scalar of fixed type) a region of a byte block holding
that entry for all ``n`` sub-envs. A sub-env writes its entries into its slots
(:meth:`InfoLayout.writer`, a few hundred nanoseconds an entry, no pickling) and the batched dict
is a copy of each region (:meth:`InfoLayout.stacker`), equal to what ``_add_info`` builds, dtypes
and masks included. Entries that are not numbers (``None``, strings, lists, objects) travel
beside the block as a list, in the layout's order.

An info that does not fit the layout (another key set, a type that changed, ``final_obs``)
makes the writer return ``None``; the caller then batches the dicts as they are
with ``_add_info`` (:meth:`InfoLayout.read` gives back a dict from the block for that).
"""

from __future__ import annotations

import operator
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["InfoLayout"]

_ARRAY, _SCALAR, _OBJECT, _DICT = range(4)
_NUMERIC_SCALARS = (int, float, bool)
_ALIGN = 8


def _kind(value: Any) -> int:
    """How ``_add_info`` batches ``value``: arrays and numbers into typed arrays, dicts
    recursively, anything else into an object array."""
    if isinstance(value, dict):
        return _DICT
    if isinstance(value, np.ndarray):
        return _OBJECT if value.dtype.hasobject else _ARRAY
    if type(value) in _NUMERIC_SCALARS or isinstance(value, np.number):
        return _SCALAR
    return _OBJECT


class InfoLayout:
    """Where each numeric entry of an info dict (nested dicts included) lies in a block of
    ``n`` sub-envs: for an entry of ``b`` bytes, ``n * b`` bytes at its offset, sub-env ``i``'s
    at ``offset + i * b``. Built from one info dict by :meth:`of`; picklable (it holds keys,
    dtypes, shapes and types only)."""

    def __init__(self, root: tuple, n: int, nbytes: int):
        self.root, self.n, self.nbytes = root, n, nbytes

    @classmethod
    def of(cls, info: dict[str, Any], n: int) -> InfoLayout | None:
        """The layout of ``info`` for ``n`` sub-envs, or None when it has a ``final_obs``
        (``_add_info`` batches it apart) or an array of objects."""
        if "final_obs" in info:
            return None
        offset = [0]

        def level(d: dict[str, Any]) -> tuple | None:
            items = []
            for key, value in d.items():
                kind = _kind(value)
                if kind == _DICT:
                    sub = level(value)
                    if sub is None:
                        return None
                    items.append((key, _DICT, sub, None))
                elif kind == _OBJECT:
                    if isinstance(value, np.ndarray):
                        return None
                    items.append((key, _OBJECT, None, None))
                else:
                    if kind == _ARRAY:
                        dtype, shape, check = value.dtype, value.shape, (value.dtype, value.shape)
                    else:
                        dtype, shape, check = np.dtype(type(value)), (), type(value)
                    size = int(dtype.itemsize * int(np.prod(shape, dtype=np.int64)))
                    items.append((key, kind, (offset[0], dtype, shape, size), check))
                    offset[0] += -(-n * size // _ALIGN) * _ALIGN
            return tuple(d), tuple(items)

        root = level(info)
        return None if root is None else cls(root, n, offset[0])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, InfoLayout) and (self.root, self.n) == (other.root, other.n)

    def __hash__(self) -> int:
        return hash((self.root, self.n))

    # ------------------------------------------------------------------ one sub-env
    def _plan(self, block: np.ndarray, i: int) -> tuple:
        """The layout's tree with sub-env ``i``'s slot in ``block`` (a view) at each number."""
        def level(node: tuple) -> tuple:
            items = []
            for _, kind, ref, check in node[1]:
                if kind == _DICT:
                    items.append((kind, level(ref), None))
                elif kind == _OBJECT:
                    items.append((kind, None, None))
                else:
                    off, dtype, shape, size = ref
                    view = block[off + i * size:off + (i + 1) * size].view(dtype).reshape(shape)
                    items.append((kind, view, check))
            return node[0], items
        return level(self.root)

    def writer(self, block: np.ndarray, i: int) -> Callable[[dict[str, Any]], list[Any] | None]:
        """A function that copies an info dict's numeric entries into sub-env ``i``'s slots in
        ``block`` (a uint8 array of at least :attr:`nbytes`) and returns its other entries in
        order, or None (nothing to rely on written) when the info does not fit the layout."""
        plan = self._plan(block, i)

        def write(info: dict[str, Any]) -> list[Any] | None:
            objects: list[Any] = []
            return objects if _write(plan, info, objects) else None
        return write

    def read(self, block: np.ndarray, i: int, objects: list[Any]) -> dict[str, Any]:
        """Sub-env ``i``'s info dict back from ``block`` and its ``objects``: the values its
        writer was given (arrays as copies, scalars of the same type)."""
        objs = iter(objects)

        def level(node: tuple) -> dict[str, Any]:
            keys, items = node
            d: dict[str, Any] = {}
            for key, (kind, ref, check) in zip(keys, items):
                if kind == _DICT:
                    d[key] = level(ref)
                elif kind == _OBJECT:
                    d[key] = next(objs)
                elif kind == _ARRAY:
                    d[key] = ref.copy()
                else:
                    d[key] = check(ref[()])
            return d
        return level(self._plan(block, i))

    # ------------------------------------------------------------------ all sub-envs
    def stacker(self, block: np.ndarray) -> Callable[[list[list[Any]]], dict[str, Any]]:
        """A function of the sub-envs' ``objects`` lists (from their writers) that returns the
        batched info of all ``n`` sub-envs, each of which wrote its entries into ``block`` with
        this layout: fresh arrays, as ``VectorEnv._add_info`` builds them from the ``n`` dicts
        (the ``_key`` masks are rows of one array made for the step). The views into ``block``
        and the order of the values are worked out once, here: a step copies the arrays, makes
        the object columns and the masks into one list and builds each dict from it."""
        n = self.n
        views: list[np.ndarray] = []
        levels: list[tuple[tuple[str, ...], list[tuple[str, int]]]] = []
        counts = {"objects": 0, "masks": 0}

        def plan(node: tuple) -> list[tuple[str, int]]:
            # (category, index) of each value in the output order: key, _key, key, _key, ...
            out: list[tuple[str, int]] = []
            keys: list[str] = []
            for key, kind, ref, _ in node[1]:
                if kind == _DICT:
                    plan(ref)
                    value = ("dicts", len(levels) - 1)
                elif kind == _OBJECT:
                    value = ("objects", counts["objects"])
                    counts["objects"] += 1
                else:
                    off, dtype, shape, size = ref
                    value = ("arrays", len(views))
                    views.append(block[off:off + n * size].view(dtype).reshape((n, *shape)))
                out += [value, ("masks", counts["masks"])]
                counts["masks"] += 1
                keys += [key, "_" + key]
            levels.append((tuple(keys), out))
            return out

        plan(self.root)
        start = {"arrays": 0, "objects": len(views)}
        start["masks"] = start["objects"] + counts["objects"]
        start["dicts"] = start["masks"] + counts["masks"]
        compiled = [(keys, _getter([start[c] + j for c, j in order])) for keys, order in levels]
        mask_shape = (counts["masks"], n)

        def stack(objects: list[list[Any]]) -> dict[str, Any]:
            pool = [v.copy() for v in views]
            pool += [np.fromiter(column, dtype=object, count=n)    # a tuple stays one element
                     for column in zip(*objects)]
            pool += list(np.ones(mask_shape, dtype=np.bool_))
            for keys, values in compiled:                 # nested dicts before their parent
                pool.append(dict(zip(keys, values(pool))))
            return pool[-1]
        return stack


def _getter(indices: list[int]) -> Callable[[list[Any]], tuple]:
    """A function of a list that returns its items at ``indices``, as a tuple."""
    if len(indices) > 1:
        return operator.itemgetter(*indices)
    return lambda items: tuple(items[j] for j in indices)


def _write(node: tuple, d: dict[str, Any], objects: list[Any]) -> bool:
    keys, items = node
    if not isinstance(d, dict) or tuple(d) != keys:
        return False
    for v, (kind, slot, check) in zip(d.values(), items):
        if kind == _ARRAY:
            if type(v) is not np.ndarray or v.shape != check[1] or \
                    v.dtype is not check[0] and v.dtype != check[0]:
                return False
            slot[...] = v
        elif kind == _SCALAR:
            if type(v) is not check:
                return False
            slot[()] = v
        elif kind == _OBJECT:
            if _kind(v) != _OBJECT:
                return False
            objects.append(v)
        elif not _write(slot, v, objects):
            return False
    return True
