"""Saved states as data: one file format for the run checkpoint and the FMU states.

A state file is an uncompressed zip archive:

- ``header.json``: ``{"format": "robomould-state", "version": FORMAT_VERSION, "kind": ...,
  "meta": {...}, "sha256": ...}`` -- ``kind`` says what the file holds ("checkpoint",
  "fmu-state"), ``meta`` what it belongs to (the scenario, the FMU's model and version), and
  ``sha256`` is the digest of every other member (name, length and bytes, in name order);
- ``tree.json``: the saved object as JSON, every array replaced by a reference to a member;
- ``arrays/<k>.npy``: the arrays (and numpy scalars, and ``bytes`` as uint8), read with
  ``np.load(..., allow_pickle=False)``.

The tree holds only None, bool, int, float (JSON keeps their exact value: ``repr`` round
trips; NaN and infinities as JSON's NaN/Infinity), str, lists, and these tagged objects:
``{"$array": member}``, ``{"$scalar": member}``, ``{"$bytes": member}``, ``{"$tuple": [...]}``
and ``{"$dict": [[key, value], ...]}`` (a dict whose keys are not all plain strings).  Nothing
else is accepted: loading builds plain data and never imports, calls or constructs anything
named in the file, so a hostile file can at worst be refused.  Every refusal is a
:class:`StateFileError` (a :class:`UserError`, one line, naming what differs).
"""
from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from typing import Any, Mapping

import numpy as np

from robomould.scenario.errors import UserError

__all__ = ["FORMAT", "FORMAT_VERSION", "StateFileError", "dumps", "loads", "first_difference"]

FORMAT = "robomould-state"
#: bumped whenever the layout of the file or of the tree changes
FORMAT_VERSION = 1

_TAGS = ("$array", "$scalar", "$bytes", "$tuple", "$dict")
#: refuse members bigger than this before reading them (a state is tens of MB at most)
_MAX_MEMBER_BYTES = 8 << 30


class StateFileError(UserError):
    """A state file that cannot be used: corrupt, another format version, another owner."""


# ------------------------------------------------------------------------------ writing
class _Encoder:
    def __init__(self):
        self.members: dict[str, bytes] = {}

    def _member(self, arr: np.ndarray) -> str:
        if arr.dtype.hasobject:
            raise TypeError(f"state file: arrays of Python objects cannot be stored (dtype {arr.dtype})")
        buf = io.BytesIO()
        np.save(buf, arr, allow_pickle=False)
        name = f"arrays/{len(self.members)}.npy"
        self.members[name] = buf.getvalue()
        return name

    def encode(self, obj: Any) -> Any:
        if obj is None or isinstance(obj, (bool, str)):
            return obj
        if isinstance(obj, int) and not isinstance(obj, np.generic):
            return int(obj)
        if isinstance(obj, float) and not isinstance(obj, np.generic):
            return float(obj)
        if isinstance(obj, np.ndarray):
            return {"$array": self._member(obj)}
        if isinstance(obj, np.generic):
            return {"$scalar": self._member(np.asarray(obj))}
        if isinstance(obj, (bytes, bytearray, memoryview)):
            return {"$bytes": self._member(np.frombuffer(bytes(obj), dtype=np.uint8))}
        if isinstance(obj, tuple):
            return {"$tuple": [self.encode(v) for v in obj]}
        if isinstance(obj, list):
            return [self.encode(v) for v in obj]
        if isinstance(obj, Mapping):
            if all(isinstance(k, str) and not k.startswith("$") for k in obj):
                return {k: self.encode(v) for k, v in obj.items()}
            return {"$dict": [[self.encode(k), self.encode(v)] for k, v in obj.items()]}
        raise TypeError(f"state file: cannot store a {type(obj).__module__}.{type(obj).__qualname__} "
                        "(only None, bool, int, float, str, bytes, numpy arrays/scalars, lists, tuples, dicts)")


def _digest(members: Mapping[str, bytes]) -> str:
    h = hashlib.sha256()
    for name in sorted(members):
        data = members[name]
        h.update(name.encode())
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()


def dumps(tree: Any, *, kind: str, meta: Mapping[str, Any] | None = None) -> bytes:
    """The state file (bytes) holding ``tree``; ``meta`` (JSON) says what it belongs to."""
    enc = _Encoder()
    encoded = enc.encode(tree)
    members = dict(enc.members)
    members["tree.json"] = json.dumps(encoded, separators=(",", ":")).encode()
    header = {"format": FORMAT, "version": FORMAT_VERSION, "kind": kind, "meta": dict(meta or {}),
              "sha256": _digest(members)}
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", compression=zipfile.ZIP_STORED) as z:
        z.writestr("header.json", json.dumps(header, indent=1))
        for name, data in members.items():
            z.writestr(name, data)
    return out.getvalue()


# ------------------------------------------------------------------------------ reading
class _Decoder:
    def __init__(self, members: Mapping[str, bytes], what: str):
        self.members, self.what = members, what

    def _array(self, name: Any) -> np.ndarray:
        if not isinstance(name, str) or name not in self.members or not name.startswith("arrays/"):
            raise StateFileError(f"{self.what}: the tree refers to a missing array member {str(name)[:60]!r}")
        try:
            return np.load(io.BytesIO(self.members[name]), allow_pickle=False)
        except Exception as e:  # an object array (needs pickle) or a damaged .npy
            raise StateFileError(f"{self.what}: array member {name} is not a plain .npy array "
                                 f"({type(e).__name__})") from None

    def decode(self, obj: Any) -> Any:
        if obj is None or isinstance(obj, (bool, int, float, str)):
            return obj
        if isinstance(obj, list):
            return [self.decode(v) for v in obj]
        if isinstance(obj, dict):
            special = [k for k in obj if k.startswith("$")]
            if not special:
                return {k: self.decode(v) for k, v in obj.items()}
            tag = special[0]
            if len(obj) != 1 or tag not in _TAGS:
                raise StateFileError(f"{self.what}: unknown entry {tag[:40]!r} in the state tree (allowed: "
                                     f"{', '.join(_TAGS)}); the file was not written by robomould")
            val = obj[tag]
            if tag == "$array":
                return self._array(val)
            if tag == "$scalar":
                a = self._array(val)
                if a.shape != ():
                    raise StateFileError(f"{self.what}: scalar member {val} has shape {a.shape}")
                return a[()]
            if tag == "$bytes":
                a = self._array(val)
                if a.dtype != np.uint8 or a.ndim != 1:
                    raise StateFileError(f"{self.what}: bytes member {val} is not a uint8 vector")
                return a.tobytes()
            if not isinstance(val, list):
                raise StateFileError(f"{self.what}: {tag} entry is not a list")
            if tag == "$tuple":
                return tuple(self.decode(v) for v in val)
            out = {}
            for pair in val:  # "$dict"
                if not (isinstance(pair, list) and len(pair) == 2):
                    raise StateFileError(f"{self.what}: $dict entry is not a [key, value] pair")
                key = self.decode(pair[0])
                try:
                    out[key] = self.decode(pair[1])
                except TypeError:  # an unhashable key (a list)
                    raise StateFileError(f"{self.what}: $dict key of type {type(key).__name__} is not hashable") from None
            return out
        raise StateFileError(f"{self.what}: unexpected {type(obj).__name__} in the state tree")


def _json(data: bytes, what: str, member: str) -> Any:
    def no_constant(name):  # NaN/Infinity are fine; anything else JSON does not know is refused
        return {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}[name]
    try:
        return json.loads(data.decode("utf-8"), parse_constant=no_constant)
    except Exception as e:
        raise StateFileError(f"{what}: {member} is not valid JSON ({type(e).__name__})") from None


def loads(data: bytes, *, kind: str, what: str = "state file") -> tuple[dict, Any]:
    """``(meta, tree)`` of a state file written by :func:`dumps` with the same ``kind``.

    Refuses (StateFileError, one line starting with ``what``) anything that is not such a
    file: random or truncated bytes, another format version or kind, a checksum mismatch, an
    unknown tree entry.  The caller checks ``meta`` (scenario, model) against its own."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise StateFileError(f"{what}: expected bytes, got {type(data).__name__}")
    data = bytes(data)
    if not data:
        raise StateFileError(f"{what}: the file is empty")
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = {i.filename: i for i in z.infolist()}
            if "header.json" not in infos:
                raise StateFileError(f"{what}: not a robomould state file (no header.json member)")
            if infos["header.json"].header_offset != 0:  # e.g. a truncated file read up to a nested state
                raise StateFileError(f"{what}: not a robomould state file, or truncated/corrupt (the archive "
                                     "does not begin at the start of the file)")
            for i in infos.values():
                if i.compress_type != zipfile.ZIP_STORED or i.file_size > _MAX_MEMBER_BYTES:
                    raise StateFileError(f"{what}: member {i.filename[:60]!r} is compressed or too large; "
                                         "the file was not written by robomould")
            members = {name: z.read(name) for name in infos}
    except StateFileError:
        raise
    except Exception as e:  # zipfile.BadZipFile, truncated members (CRC), OSError ...
        raise StateFileError(f"{what}: not a robomould state file, or truncated/corrupt "
                             f"({type(e).__name__}: {str(e)[:80]})") from None
    header = _json(members.pop("header.json"), what, "header.json")
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise StateFileError(f"{what}: not a robomould state file (header format "
                             f"{str(header.get('format') if isinstance(header, dict) else header)[:40]!r})")
    if header.get("version") != FORMAT_VERSION:
        raise StateFileError(f"{what}: format version {str(header.get('version'))[:20]} but this robomould reads "
                             f"version {FORMAT_VERSION}; re-create it with this version")
    if header.get("kind") != kind:
        raise StateFileError(f"{what}: holds a {str(header.get('kind'))[:40]!r}, expected a {kind!r}")
    if header.get("sha256") != _digest(members):
        raise StateFileError(f"{what}: checksum mismatch (sha256 of the contents differs from the header's): "
                             "the file is corrupt or was edited")
    meta = header.get("meta")
    if not isinstance(meta, dict):
        raise StateFileError(f"{what}: header meta is not a JSON object")
    if "tree.json" not in members:
        raise StateFileError(f"{what}: no tree.json member")
    tree = _Decoder(members, what).decode(_json(members["tree.json"], what, "tree.json"))
    return meta, tree


def first_difference(a: Mapping[str, Any], b: Mapping[str, Any], prefix: str = "") -> str | None:
    """The first dotted key (in ``a``'s order, then ``b``'s extra keys) whose value differs
    between the nested mappings ``a`` and ``b``; None when they are equal."""
    for k in list(a) + [k for k in b if k not in a]:
        key = f"{prefix}{k}"
        if k not in a or k not in b:
            return key
        va, vb = a[k], b[k]
        if isinstance(va, Mapping) and isinstance(vb, Mapping):
            d = first_difference(va, vb, key + ".")
            if d is not None:
                return d
        elif va != vb or type(va) is not type(vb):
            return key
    return None
