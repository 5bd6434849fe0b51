"""Design files: what `blade design -o` writes and the nodes load (NumPy ``.npz``).

A design file is self-describing: arrays of the discrete design (Ad, Bd, Bwd, C, K, M, ...)
plus one JSON entry ``meta`` holding the design parameters, the blade's full content (so a
node can rebuild the plant), both digests and the software version. The nodes compare the
``digest`` they load with the one their peers announce and refuse a mismatch.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import __version__
from .blade import Blade, blade_from_dict
from .control import Design, DesignParameters
from .errors import BladeError
from .sampled_loop import LoopStability
from .sensorchain import NO_FILTER, AntiAliasFilter, parse_filter

FloatArray = NDArray[Any]  # float arrays (complex for kept_eigenvalues)
FORMAT = "active-blade-loop/design/2"
ARRAYS = ("Ad", "Bd", "Bwd", "C", "K", "M", "q", "Qn", "Rn", "closed_loop_freq",
          "closed_loop_damping", "kept_eigenvalues", "basis", "projector", "P_post")


class DesignFileError(BladeError, ValueError):
    """A design file is missing, unreadable or inconsistent (names the file and the key)."""


@dataclasses.dataclass(frozen=True)
class DesignFile:
    """The contents of a design file (what the estimator and LQR nodes run on)."""

    path: str
    params: DesignParameters
    digest: str
    blade_digest: str
    blade: Blade
    classes: tuple[str, ...]
    arrays: dict[str, FloatArray]
    meta: dict[str, Any]
    filter: AntiAliasFilter | None = None
    controller_modes: int = 13
    why: str = ""
    stability: dict[str, LoopStability] = dataclasses.field(default_factory=dict)

    def __getattr__(self, name: str) -> FloatArray:
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            out: FloatArray = arrays[name]
            return out
        raise AttributeError(name)

    @property
    def dt(self) -> float:
        """Sample time of the design (s)."""
        return self.params.dt


def design_arrays(des: Design) -> dict[str, FloatArray]:
    """The arrays a design file stores."""
    return {
        "Ad": des.Ad, "Bd": des.Bd, "Bwd": des.Bwd, "C": des.C, "K": des.K, "M": des.M,
        "q": des.q, "Qn": des.Qn, "Rn": des.Rn, "closed_loop_freq": des.closed_loop_freq,
        "closed_loop_damping": des.closed_loop_damping,
        "kept_eigenvalues": des.kept.eigenvalues, "basis": des.model.basis,
        "projector": des.model.projector, "P_post": des.P_post,
    }


def save_design(des: Design, blade: Blade, path: str | Path,
                extra: dict[str, Any] | None = None) -> Path:
    """Write ``des`` to ``path`` (``.npz``); raises OSError with the path on failure."""
    meta = {
        "format": FORMAT, "software_version": __version__, "digest": des.digest,
        "blade_digest": des.blade_digest, "params": des.params.as_dict(),
        "blade": json.loads(json.dumps(dict(blade.data), default=float)),
        "blade_source": blade.source, "classes": list(des.kept.classes),
        "sensor_filter": NO_FILTER if des.filter is None else des.filter.spec,
        "controller_modes": des.controller_modes, "controller_modes_why": des.why,
        "stability": {k: v.as_dict() for k, v in des.stability.items()},
        **(extra or {}),
    }
    out = Path(path)
    arrays = {k: np.asarray(v) for k, v in design_arrays(des).items()}
    with out.open("wb") as fh:
        np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    return out


def design_meta(path: str | Path) -> dict[str, Any]:
    """The metadata of a design file (digest, parameters, blade, ...) without loading its
    arrays: what a caller needs to describe a run cheaply.

    Raises:
        DesignFileError: missing file, or not a design file.
    """
    meta: dict[str, Any] = _read_npz(str(path), only=("meta",))["meta"]
    return meta


#: Largest uncompressed size of one entry and of all entries of a design file (bytes): a
#: full-order design of the ATR is a few MB; a file that declares more is refused before
#: anything is decompressed (a zip bomb must not exhaust memory).
MAX_ENTRY_BYTES = 256 << 20
MAX_TOTAL_BYTES = 1 << 30


def _check_entries(src: str) -> None:
    """Refuse design file ``src`` unless it is a zip whose entries are .npy arrays of at most
    `MAX_ENTRY_BYTES` each (their headers' shapes agreeing with the declared sizes) and
    `MAX_TOTAL_BYTES` in all — read from the zip directory and the arrays' headers only."""
    import zipfile

    from numpy.lib import format as npy

    try:
        with zipfile.ZipFile(src) as zf:
            infos = zf.infolist()
            total = sum(i.file_size for i in infos)
            if total > MAX_TOTAL_BYTES:
                msg = (f"{src}: its entries declare {total} bytes uncompressed (more than "
                       f"{MAX_TOTAL_BYTES}): not a design file")
                raise DesignFileError(msg)
            for info in infos:
                if info.file_size > MAX_ENTRY_BYTES:
                    msg = (f"{src}: entry {info.filename!r} declares {info.file_size} bytes "
                           f"uncompressed (more than {MAX_ENTRY_BYTES}): not a design file")
                    raise DesignFileError(msg)
                with zf.open(info) as fh:
                    version = npy.read_magic(fh)
                    shape, _, dtype = (npy.read_array_header_1_0(fh) if version == (1, 0)
                                       else npy.read_array_header_2_0(fh))
                size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
                if size > info.file_size:
                    msg = (f"{src}: entry {info.filename!r} claims a {shape} {dtype} array "
                           f"in {info.file_size} bytes: not a design file")
                    raise DesignFileError(msg)
    except FileNotFoundError:
        msg = f"{src}: no such design file"
        raise DesignFileError(msg) from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        if isinstance(exc, DesignFileError):
            raise
        msg = f"{src}: not a design file ({exc})"
        raise DesignFileError(msg) from None


def _read_npz(src: str, only: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The entries of design file ``src`` (``only``: just these, the rest stays on disk);
    its ``meta`` entry must be there and be a JSON object."""
    _check_entries(src)
    try:
        with np.load(src, allow_pickle=False) as data:
            content = {k: data[k] for k in (data.files if only is None else only)
                       if k in data.files}
    except (OSError, ValueError, EOFError) as exc:
        msg = f"{src}: not a design file ({exc})"
        raise DesignFileError(msg) from None
    if "meta" not in content:
        msg = f"{src}: key 'meta' missing: not a design file"
        raise DesignFileError(msg)
    try:
        meta = json.loads(str(content["meta"]))
    except ValueError as exc:
        msg = f"{src}: key 'meta': not JSON ({exc})"
        raise DesignFileError(msg) from None
    if not isinstance(meta, dict):
        msg = f"{src}: key 'meta': expected a JSON object, got {type(meta).__name__}"
        raise DesignFileError(msg)
    content["meta"] = meta
    return content


def _params(src: str, raw: Any) -> DesignParameters:
    """The design parameters of file ``src``'s ``meta.params`` (checked)."""
    if not isinstance(raw, dict):
        msg = f"{src}: key 'params': expected an object of design parameters"
        raise DesignFileError(msg)
    known = {f.name for f in dataclasses.fields(DesignParameters)}
    unknown = sorted(set(raw) - known)
    if unknown:
        msg = f"{src}: key 'params.{unknown[0]}': not a design parameter"
        raise DesignFileError(msg)
    raw = dict(raw)
    for key in ("omega", "modal_weights"):
        if raw.get(key) is not None:
            raw[key] = tuple(raw[key])
    try:
        params = DesignParameters(**raw)
        params.validate()
    except (TypeError, ValueError) as exc:
        msg = f"{src}: key 'params': {exc}"
        raise DesignFileError(msg) from None
    return params


def load_design(path: str | Path) -> DesignFile:
    """Read a design file written by :func:`save_design`.

    Raises:
        DesignFileError: missing file, not a design file, or a missing/malformed entry.
    """
    src = str(path)
    content = _read_npz(src)
    meta = content.pop("meta")
    if meta.get("format") != FORMAT:
        msg = f"{src}: key 'format': expected {FORMAT!r}, got {meta.get('format')!r}"
        raise DesignFileError(msg)
    for key in ARRAYS:
        if key not in content:
            msg = f"{src}: array '{key}' missing"
            raise DesignFileError(msg)
    params = _params(src, meta.get("params"))
    if not isinstance(meta.get("blade"), dict):
        msg = f"{src}: key 'blade': expected the blade's data"
        raise DesignFileError(msg)
    blade = blade_from_dict(meta["blade"], f"{src}:blade")
    arrays = {k: np.asarray(v) for k, v in content.items()}
    n_x, n_act = arrays["Ad"].shape[0], arrays["Bd"].shape[1]
    if any(arrays[k].ndim != 2 for k in ("Ad", "Bd", "C", "K", "M")):
        msg = f"{src}: arrays 'Ad', 'Bd', 'C', 'K' and 'M' must be matrices"
        raise DesignFileError(msg)
    for key in ("Bd", "M"):
        if arrays[key].shape[0] != n_x:
            msg = f"{src}: array '{key}' has {arrays[key].shape[0]} rows, expected {n_x}"
            raise DesignFileError(msg)
    expected = n_x + params.delay_steps * n_act  # K also acts on the commands in flight
    if arrays["K"].shape != (n_act, expected):
        msg = (f"{src}: array 'K' has shape {arrays['K'].shape}, expected ({n_act}, {expected})"
               f" (n_x {n_x} + delay_steps {params.delay_steps} x {n_act} actuators)")
        raise DesignFileError(msg)
    try:
        filt = parse_filter(str(meta["sensor_filter"]), f"{src}: key 'sensor_filter'")
        stability = {k: LoopStability.from_dict(v) for k, v in meta["stability"].items()}
        n_ctrl = int(meta["controller_modes"])
        digest, blade_digest = str(meta["digest"]), str(meta["blade_digest"])
        classes = tuple(str(c) for c in meta["classes"])
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        msg = (f"{src}: the sensor filter, controller size, digests, classes or stability "
               f"record is invalid ({type(exc).__name__}: {exc})")
        raise DesignFileError(msg) from None
    return DesignFile(src, params, digest, blade_digest, blade, classes, arrays, meta, filt,
                      n_ctrl, str(meta.get("controller_modes_why", "")), stability)


def design_cache_dir() -> Path:
    """Where computed designs are cached: ``$BLADE_DESIGN_CACHE`` or the user cache."""
    env = os.environ.get("BLADE_DESIGN_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "active-blade-loop" / "designs"


def design_for(blade_name: str, params: DesignParameters, cache: Path | None = None,
               log: Callable[[str], None] | None = None) -> Path:
    """The design file of ``blade_name`` + ``params``, computed once and cached by digest.

    Raises:
        BladeError / ValueError: bad blade or parameters.
    """
    import fcntl

    from .blade import load_blade
    from .control import design, digest
    from .plant import build_plant

    blade = load_blade(blade_name)
    dig = digest(blade.digest(), params)
    folder = design_cache_dir() if cache is None else cache
    path = folder / f"{dig}.npz"
    if _cached(path, dig):
        return path
    folder.mkdir(parents=True, exist_ok=True)
    # One computation for every process that asks at once (three nodes started together):
    # the first takes the lock and computes, the others wait and find it cached.
    with (folder / f"{dig}.lock").open("a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if _cached(path, dig):
            return path
        if log is not None:
            log(f"computing the design {dig[:12]} of {blade.name} (cached in {folder}) ...")
        plant = build_plant(blade, None if params.omega is None else np.array(params.omega))
        des = design(plant, params)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        save_design(des, blade, tmp)
        tmp.replace(path)
    return path


def _cached(path: Path, dig: str) -> bool:
    """Whether the cache holds an intact design file of digest ``dig`` at ``path`` (a
    damaged one is computed again)."""
    if not path.is_file():
        return False
    try:
        return load_design(path).digest == dig
    except DesignFileError:
        return False
