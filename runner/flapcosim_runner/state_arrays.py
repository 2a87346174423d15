"""In-process component states as named arrays plus a JSON layout: data only, no pickle.

`to_arrays(value)` flattens a tree of numpy arrays, numbers, strings, tuples, lists,
str-keyed dicts and a few known frozen dataclasses (the UVLM snapshot, its bound
geometry, the aerodynamic load) into {"layout": <JSON bytes>, "a0": array, ...};
`from_arrays` rebuilds it, arrays read-only (snapshots rely on that). Only the
dataclasses named in `_KNOWN_CLASSES` can be rebuilt, so a checkpoint can never make
the runner construct anything else. Private fields (a leading underscore, e.g. the
snapshot's transport cache) are derived data: left out and rebuilt by the class.

This is the runner's one seam for serializing in-process snapshots; it can later
be switched to `flapcosim.state_codec` (issue 12) without touching the checkpoints'
callers.
"""
from __future__ import annotations

import dataclasses
import json
from typing import Any

import numpy as np

LAYOUT_KEY = "layout"


class StateArraysError(ValueError):
    """A state cannot be flattened, or stored arrays do not describe a known state."""


def _known_classes() -> dict[str, type]:
    from flapcosim.aerodynamics.geometry import BoundGeometry
    from flapcosim.aerodynamics.solver import AeroLoad, AeroSnapshot

    return {cls.__name__: cls for cls in (AeroSnapshot, BoundGeometry, AeroLoad)}


def to_arrays(value: Any) -> dict[str, np.ndarray]:
    """Flatten `value` into named arrays; the layout is stored as UTF-8 JSON bytes."""
    arrays: dict[str, np.ndarray] = {}
    known = _known_classes()

    def encode(item: Any) -> Any:
        if isinstance(item, np.ndarray):
            if item.dtype == object:
                raise StateArraysError("object arrays cannot be stored as data")
            key = f"a{len(arrays)}"
            arrays[key] = np.array(item, copy=True)
            return {"array": key}
        if isinstance(item, (bool, int, float, str)) or item is None:
            return {"value": item}
        if isinstance(item, np.generic):
            return {"value": item.item()}
        if isinstance(item, tuple):
            return {"tuple": [encode(v) for v in item]}
        if isinstance(item, list):
            return {"list": [encode(v) for v in item]}
        if isinstance(item, dict):
            if not all(isinstance(k, str) for k in item):
                raise StateArraysError(f"dict keys must be strings, got {list(item)!r}")
            return {"dict": {k: encode(v) for k, v in item.items()}}
        if dataclasses.is_dataclass(item) and type(item).__name__ in known:
            fields = {f.name: encode(getattr(item, f.name)) for f in dataclasses.fields(item) if not f.name.startswith("_")}
            return {"class": type(item).__name__, "fields": fields}
        raise StateArraysError(f"cannot store a {type(item).__name__} as data")

    layout = encode(value)
    arrays[LAYOUT_KEY] = np.frombuffer(json.dumps(layout).encode("utf-8"), dtype=np.uint8).copy()
    return arrays


def from_arrays(arrays: dict[str, np.ndarray]) -> Any:
    """Rebuild what `to_arrays` flattened (arrays read-only)."""
    known = _known_classes()
    try:
        layout = json.loads(bytes(np.asarray(arrays[LAYOUT_KEY], dtype=np.uint8)).decode("utf-8"))
    except (KeyError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StateArraysError(f"stored state has no readable layout ({exc})") from None

    def decode(node: Any) -> Any:
        if not isinstance(node, dict) or len(node) not in (1, 2):
            raise StateArraysError(f"malformed state layout node {node!r}")
        if "array" in node:
            array = np.array(arrays[node["array"]], copy=True)
            array.flags.writeable = False
            return array
        if "value" in node:
            return node["value"]
        if "tuple" in node:
            return tuple(decode(v) for v in node["tuple"])
        if "list" in node:
            return [decode(v) for v in node["list"]]
        if "dict" in node:
            return {k: decode(v) for k, v in node["dict"].items()}
        if "class" in node:
            cls = known.get(node["class"])
            if cls is None:
                raise StateArraysError(f"stored state names an unknown class {node['class']!r}")
            return cls(**{k: decode(v) for k, v in node["fields"].items()})
        raise StateArraysError(f"malformed state layout node {node!r}")

    try:
        return decode(layout)
    except KeyError as exc:
        raise StateArraysError(f"stored state lacks the array {exc}") from None
    except TypeError as exc:  # a class rebuilt with the wrong fields
        raise StateArraysError(f"stored state does not fit this version's classes: {exc}") from None
