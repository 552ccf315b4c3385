"""Safe files: atomic writes, sealed torch files and strict JSON.

* Atomic: a temporary file in the same folder, then ``os.replace``; a crash mid-write never
  leaves a half-written checkpoint, model or summary behind (readers see the old file or the new
  one), and :func:`remove_stale_tmp` clears the temporary files a killed writer left.
* Sealed: :func:`atomic_torch_save` writes ``MAGIC``, a JSON header with the SHA-256 of the
  payload and the raw ``torch.save`` payload. :func:`load_torch_file` checks the checksum on
  those raw bytes *before* anything is deserialised, then reads the payload with
  ``torch.load(weights_only=True)``: loading never runs code from a file (no pickle). Any
  unusable file (missing, empty, truncated, text, bit-flipped, holding arbitrary objects)
  raises one :class:`~torchrl_maple.errors.CheckpointError` naming the file. Files of earlier
  versions load the same safe way; one that cannot is converted, knowingly, with
  ``python -m torchrl_maple.io convert OLD NEW``.
* Strict JSON: :func:`atomic_write_json` writes ``null`` for NaN, inf and missing numbers, so
  every JSON file the package writes parses with strict parsers.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import io
import json
import logging
import math
import os
import pickle
import re
import sys
import warnings
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import torch

from torchrl_maple.errors import (
    ArgumentTypeError,
    CheckpointError,
    CheckpointNotFoundError,
    ConfigError,
    MapleError,
)

SEALED_FORMAT = "torchrl_maple.sealed/2"
"""Format tag in the JSON header of a sealed file (``MAGIC``, header line, payload)."""
MAGIC = b"TORCHRL_MAPLE_SEALED\n"
"""The first bytes of a sealed file: a sealed file is never a pickle."""
LEGACY_SEALED_FORMAT = "torchrl_maple.sealed/1"
"""Earlier sealed files: a ``torch.save`` of ``{"format", "sha256", "nbytes", "payload"}``."""
_MAX_HEADER = 4096
_TMP = re.compile(r"^\.(?P<name>.+)\.tmp(?P<pid>\d+)$")
log = logging.getLogger(__name__)


def atomic_write_with(path: str | os.PathLike, write) -> Path:
    """``write(tmp)`` then ``os.replace(tmp, path)``: readers see the old file or the new, and a
    failed write leaves no temporary behind (``write`` takes the temporary's path)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return pid != 0


def remove_stale_tmp(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporary files (``.NAME.tmpPID``) that writers killed mid-write left in
    ``directory``; files of a still-running writer are kept. Returns the removed paths."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    removed = []
    for entry in directory.iterdir():
        match = _TMP.match(entry.name)
        if match and entry.is_file() and not _pid_alive(int(match["pid"])):
            entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def atomic_torch_save(obj, path: str | os.PathLike, *, checksum: bool = True) -> Path:
    """``torch.save(obj)`` into a sealed file at ``path``, atomically.

    The file is ``MAGIC``, one JSON header line ``{"format", "sha256", "nbytes"}`` and the raw
    ``torch.save`` bytes; :func:`load_torch_file` checks the SHA-256 of those bytes before it
    deserialises anything. ``checksum=False`` writes a plain ``torch.save`` file (tests only).
    """
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    payload = buffer.getvalue()
    if not checksum:
        return atomic_write_with(path, lambda tmp: Path(tmp).write_bytes(payload))
    header = {"format": SEALED_FORMAT, "sha256": _sha256(payload), "nbytes": len(payload)}
    line = json.dumps(header, sort_keys=True).encode() + b"\n"
    return atomic_write_with(path, lambda tmp: Path(tmp).write_bytes(MAGIC + line + payload))


def load_torch_file(
    path: str | os.PathLike,
    *,
    what: str = "checkpoint",
    fix: str | None = None,
    weights_only: bool = True,
):
    """Read a file written by :func:`atomic_torch_save`, safely: no code in the file runs.

    A sealed file's checksum is checked on its raw bytes first; the payload is then read with
    ``torch.load(weights_only=True)`` (tensors, containers, numbers, strings and plain NumPy
    arrays only). A file of an earlier version (the checksummed ``sealed/1`` or a plain
    ``torch.save``) is read the same safe way; one that holds other objects is refused with the
    ``python -m torchrl_maple.io convert`` command to run on files one trusts.

    Raises:
        CheckpointNotFoundError: no such file.
        CheckpointError: the file is empty, truncated, bit-flipped, not a torch file or holds
            objects that cannot be loaded safely; the message names the file, ``what`` it
            should be and ``fix``.
    """
    if weights_only is not True:
        raise ConfigError(
            "weights_only", weights_only, "the package never unpickles files", "leave it True"
        )
    path = Path(path)
    if not path.is_file():
        raise CheckpointNotFoundError(path, f"{what} file not found", fix)
    raw = path.read_bytes()
    if not raw:
        raise CheckpointError(path, f"empty file (0 bytes), not a {what}", fix)
    if raw.startswith(MAGIC):
        return load_torch_bytes(_unseal(raw, path, what, fix), path, what, fix)
    outer = load_torch_bytes(raw, path, what, fix)  # an earlier version's file, read safely
    if not (isinstance(outer, dict) and outer.get("format") == LEGACY_SEALED_FORMAT):
        return outer
    payload = outer.get("payload")
    if not isinstance(payload, bytes) or _sha256(payload) != outer.get("sha256"):
        raise _corrupted(path, what, fix)
    return load_torch_bytes(payload, path, what, fix)


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _corrupted(path: Path, what: str, fix: str | None) -> CheckpointError:
    return CheckpointError(
        path,
        f"checksum mismatch: the {what} is corrupted (changed or damaged since it was written)",
        fix or "restore the file from a good copy, or write it again",
    )


def _unseal(raw: bytes, path: Path, what: str, fix: str | None) -> bytes:
    """The payload bytes of a sealed file, its header and SHA-256 checked (nothing unpickled)."""
    end = raw.find(b"\n", len(MAGIC), len(MAGIC) + _MAX_HEADER)
    try:
        header = json.loads(raw[len(MAGIC) : end]) if end > 0 else None
    except ValueError:
        header = None
    if not (isinstance(header, dict) and header.get("format") == SEALED_FORMAT):
        raise CheckpointError(path, f"damaged header: not a readable sealed {what}", fix)
    payload, nbytes = raw[end + 1 :], header.get("nbytes")
    if isinstance(nbytes, int) and len(payload) < nbytes:
        raise CheckpointError(
            path,
            f"truncated: {len(payload)} of {nbytes} payload bytes (the {what} was cut short)",
            fix or "restore the file from a good copy, or write it again",
        )
    if len(payload) != nbytes or _sha256(payload) != header.get("sha256"):
        raise _corrupted(path, what, fix)
    return payload


def load_torch_bytes(data: bytes, path: Path, what: str, fix: str | None = None):
    """``torch.load(weights_only=True)`` of ``data`` (plain NumPy arrays allowed): no code in
    ``data`` runs; anything else raises :class:`CheckpointError` naming ``path``."""
    try:
        with torch.serialization.safe_globals(_numpy_safe_globals()), warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "pickle protocol 4" of crafted files
            return torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        looks_pickled = data[:1] == b"\x80" or data[:4] == b"PK\x03\x04"  # pickle, torch zip
        if not looks_pickled or "weights only" not in str(err).lower():
            raise _unreadable(err, path, what, fix) from None
        found = re.search(r"GLOBAL (\S+)", str(err))
        name = found.group(1) if found else "objects other than tensors and plain data"
        raise CheckpointError(
            path,
            f"holds {name}, which cannot be loaded without running code from the file (so it "
            "was not loaded)",
            f"if you trust the file, convert it once with `python -m torchrl_maple.io convert "
            f"{path} NEW.pt`, else {fix or 'pass a file written by this package'}",
        ) from None
    except Exception as err:  # noqa: BLE001 - any other failure means an unusable file
        raise _unreadable(err, path, what, fix) from None


def _unreadable(err: Exception, path: Path, what: str, fix: str | None) -> CheckpointError:
    reason = f"{type(err).__name__}: {err}".splitlines()[0][:200]
    return CheckpointError(
        path,
        f"cannot read the file as a {what} (truncated, damaged or not a torch file; {reason})",
        fix or "pass a file written by this package",
    )


def _numpy_safe_globals() -> list:
    """Plain NumPy arrays, dtypes and scalars (RNG states, metrics): data, no code."""
    from numpy._core.multiarray import _reconstruct, scalar

    dtypes = {type(np.dtype(t)) for t in ("b", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8")}
    dtypes |= {type(np.dtype(t)) for t in ("f2", "f4", "f8", "c8", "c16", "?")}
    return [_reconstruct, scalar, np.ndarray, np.dtype, *dtypes]


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    """SHA-256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(chunk), b""):
            digest.update(block)
    return digest.hexdigest()


def to_strict_json(obj):
    """``obj`` with only strict-JSON values: non-finite floats become ``None``, tensors and
    NumPy values become lists and numbers, tuples lists, keys strings, anything else ``str``."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, (str, bool, int)):
        return obj
    if isinstance(obj, Mapping):  # dict, OmegaConf's DictConfig
        return {str(k): to_strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (Sequence, set)) and not isinstance(obj, bytes):  # list, tuple, ListConfig
        return [to_strict_json(v) for v in obj]
    if isinstance(obj, (torch.Tensor, np.ndarray, np.generic)):
        return to_strict_json(obj.tolist())
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return str(obj)


def check_path_type(value, key: str, *, what: str, fix: str) -> Path:
    """``value`` as a :class:`~pathlib.Path`, or an
    :class:`~torchrl_maple.errors.ArgumentTypeError` naming ``key`` when it is not a non-empty
    ``str`` or ``os.PathLike`` (``None``, a number, bytes, ``""``); ``what`` says which path
    (``"path"``, ``"file path"``) and ``fix`` what to pass."""
    if isinstance(value, bytes) or not isinstance(value, (str, os.PathLike)) or not str(value):
        raise ArgumentTypeError(
            key, value, f"must be a {what} (str or os.PathLike), got {type(value).__name__}", fix
        )
    return Path(os.fspath(value))


def check_output_file(out, key: str = "out", *, overwrite: bool = False) -> Path:
    """``out`` as a :class:`~pathlib.Path` a file may be written to, checked before any work.

    Raises:
        ConfigError: ``out`` is not a path, is a directory, or is an existing file and
            ``overwrite`` is false.
    """
    path = check_path_type(out, key, what="file path", fix=f"pass {key}='DIR/NAME' (a file)")
    if path.is_dir():
        raise ConfigError(key, str(path), "is a directory", "pass a file path (not a folder)")
    if path.exists() and not overwrite:
        raise ConfigError(
            key, str(path), "exists", "pass another path, or overwrite=True to replace it"
        )
    return path


def atomic_write_bytes(data: bytes, path: str | os.PathLike) -> Path:
    """Write ``data`` to ``path``, atomically (a temporary file, then ``os.replace``)."""
    return atomic_write_with(path, lambda tmp: Path(tmp).write_bytes(data))


def atomic_write_text(text: str, path: str | os.PathLike) -> Path:
    """Write ``text`` to ``path``, atomically."""
    return atomic_write_with(path, lambda tmp: Path(tmp).write_text(text))


def atomic_write_json(obj, path: str | os.PathLike, *, indent: int = 1) -> Path:
    """Write ``obj`` as strict JSON to ``path``, atomically (NaN/inf become ``null``)."""
    text = json.dumps(to_strict_json(obj), indent=indent, allow_nan=False) + "\n"
    return atomic_write_with(path, lambda tmp: Path(tmp).write_text(text))


def convert_legacy_file(old: str | os.PathLike, new: str | os.PathLike, *, overwrite: bool = False):
    """Rewrite a trusted earlier-version torch file ``old`` as a sealed file ``new``.

    This is the one place that unpickles (``weights_only=False``): run it only on files you
    trust. Configs and other objects become plain data (:func:`plain_data`); the result must
    then load safely (:func:`load_torch_file`), else nothing is written.
    """
    old, new = Path(old), Path(new)
    if not old.is_file():
        raise CheckpointNotFoundError(old, "file to convert not found", "pass an existing file")
    if new.is_dir() or (new.exists() and not overwrite):
        raise ConfigError("new", str(new), "exists", "pass another path, or --overwrite")
    obj = torch.load(old, map_location="cpu", weights_only=False)  # the user trusts this file
    if isinstance(obj, dict) and obj.get("format") == LEGACY_SEALED_FORMAT:
        if _sha256(obj.get("payload") or b"") != obj.get("sha256"):
            raise _corrupted(old, "file", None)
        obj = torch.load(io.BytesIO(obj["payload"]), map_location="cpu", weights_only=False)
    obj = plain_data(obj, str(old))
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    load_torch_bytes(buffer.getvalue(), old, "file", "it cannot be stored as plain data")
    return atomic_torch_save(obj, new)


_LEAVES = (torch.Tensor, np.ndarray, np.generic, str, bytes, int, float, complex, bool)


def plain_data(obj, where: str = "file"):
    """``obj`` as data ``torch.load(weights_only=True)`` reads: mappings (OmegaConf configs,
    dataclasses) become dicts, sequences lists or tuples, paths strings; tensors, arrays,
    numbers, strings stay. Anything else raises :class:`CheckpointError` naming where it is."""
    if obj is None or isinstance(obj, (*_LEAVES, torch.Size, torch.dtype, torch.device)):
        return obj
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        obj = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    elif hasattr(obj, "_asdict"):  # a namedtuple
        obj = dict(obj._asdict())
    elif type(obj).__module__.startswith("omegaconf"):
        from omegaconf import OmegaConf

        obj = OmegaConf.to_container(obj, resolve=True)
    elif isinstance(obj, argparse.Namespace):
        obj = vars(obj)
    if isinstance(obj, Mapping):
        kind = OrderedDict if isinstance(obj, OrderedDict) else dict
        return kind((k, plain_data(v, f"{where}[{k!r}]")) for k, v in obj.items())
    if isinstance(obj, (list, tuple, set)):
        items = [plain_data(v, f"{where}[{i}]") for i, v in enumerate(obj)]
        return tuple(items) if isinstance(obj, tuple) else items
    raise CheckpointError(
        where,
        f"a {type(obj).__module__}.{type(obj).__qualname__}, not plain data",
        "store it as a dict, list, tensor or number",
    )


def drop_csv_rows_after(
    logger, epoch: int, *, prefixes: tuple[str, ...] = ("",), keep_prefixes: tuple[str, ...] = ()
) -> int:
    """Delete the rows with step > ``epoch`` of a TorchRL ``CSVLogger``'s scalars whose names
    start with one of ``prefixes`` and none of ``keep_prefixes`` (a resumed run logs those
    steps again); returns how many were dropped. Other loggers: nothing to do."""
    log_dir = getattr(getattr(logger, "experiment", None), "log_dir", None)
    scalars = Path(log_dir) / "scalars" if isinstance(log_dir, str) else None
    if scalars is None or not scalars.is_dir():
        return 0
    dropped = 0
    for csv in sorted(scalars.rglob("*.csv")):
        name = csv.relative_to(scalars).as_posix()
        if not name.startswith(prefixes) or (keep_prefixes and name.startswith(keep_prefixes)):
            continue
        lines = csv.read_text().splitlines(keepends=True)
        keep = [line for line in lines if _csv_step(line) <= epoch]
        if len(keep) != len(lines):
            with open(csv, "r+") as f:  # in place: the logger may hold it open to append
                f.write("".join(keep))
                f.truncate()
            dropped += len(lines) - len(keep)
    return dropped


def _csv_step(line: str) -> float:
    try:
        return float(line.split(",", 1)[0])
    except ValueError:
        return -1.0  # a header or a damaged line: keep it


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m torchrl_maple.io convert OLD NEW [--overwrite]``; see convert_legacy_file."""
    args = list(sys.argv[1:] if argv is None else argv)
    overwrite = "--overwrite" in args
    args = [a for a in args if a != "--overwrite"]
    if len(args) != 3 or args[0] != "convert":
        sys.stderr.write("usage: python -m torchrl_maple.io convert OLD NEW [--overwrite]\n")
        return 2
    try:
        out = convert_legacy_file(args[1], args[2], overwrite=overwrite)
    except MapleError as err:
        sys.stderr.write(f"error: {err}\n")
        return 2
    sys.stdout.write(f"wrote {out} (sealed, loads safely)\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
