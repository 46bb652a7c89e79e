"""The figure caches, one per figure group: a tree of dicts and lists whose numpy arrays go
into ``runs/paper/results/figures_cache/<group>.npz`` and the rest into JSON beside them (the
``_meta`` entry); ``save_cache`` writes a group atomically, ``load_cache`` reads it back (None
if there is none)."""
from __future__ import annotations

import json

import numpy as np

from figcommon import CACHE


def _pack(tree, arrays: dict):
    if isinstance(tree, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = tree
        return {"__array__": key}
    if isinstance(tree, dict):
        return {k: _pack(v, arrays) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return [_pack(v, arrays) for v in tree]
    return tree.item() if isinstance(tree, np.generic) else tree


def _unpack(tree, arrays):
    if isinstance(tree, dict):
        if set(tree) == {"__array__"}:
            return arrays[tree["__array__"]]
        return {k: _unpack(v, arrays) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_unpack(v, arrays) for v in tree]
    return tree


def save_cache(group: str, tree: dict):
    from ngfpetsc.output import atomic_path
    CACHE.mkdir(parents=True, exist_ok=True)
    arrays: dict = {}
    meta = json.dumps(_pack(tree, arrays))
    with atomic_path(CACHE / f"{group}.npz") as tmp:
        np.savez_compressed(tmp, _meta=np.array(meta), **arrays)


def load_cache(group: str) -> dict | None:
    path = CACHE / f"{group}.npz"
    if not path.exists():
        return None
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if k != "_meta"}
        return _unpack(json.loads(str(f["_meta"][()])), arrays)
