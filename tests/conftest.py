"""Shared fixtures of every test directory: the paper's tables, the ATR plant, its designs and
their design files. Reference numbers come from the paper's tables or closed forms.

One session-scoped fixture per object, named by what defines it:

- ``atr_plant``: ``build_plant(load_blade("atr"))``, the ATR at its blade file's rotor speed;
- ``atr_design_<what>``: ``design(atr_plant, DesignParameters(...))``, a `Design` computed
  once per session (never from a cache: these are the designs the core's tests check);
  ``default`` (``DesignParameters()``: ζs = 0, d = 0), ``paper``
  (``DesignParameters.paper()``), ``zs008`` (ζs = 0.008), ``d1_zs008`` (d = 1, ζs = 0.008);
- ``atr_design_file_<what>``: the same parameters as a design file (``zs008`` too) (the `Path` that
  ``blade loop --design`` and the nodes take), from
  :func:`blade_model.designfile.design_for` and its cache in pytest's cache directory
  (``design_cache``: later sessions load it instead of computing it; a session that finds
  the cache empty saves its own `Design` there rather than computing it twice);
  ``atr_design_file_default_loaded``: that file as `load_design` reads it.

They are shared by every test of the session: a test that changes one (an array in place,
an attribute) works on its own ``copy.deepcopy``; each fixture checks at the end of the
session that its object is unchanged.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: shared 2-core machines

import hashlib
import json
import pickle
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import pytest

if TYPE_CHECKING:
    from blade_model.control import Design, DesignParameters
    from blade_model.designfile import DesignFile
    from blade_model.plant import Plant

SHARED_TABLES = Path(__file__).resolve().parents[1].parent / "shared" / "paper" / "tables.json"

T = TypeVar("T")


@pytest.fixture(scope="session")
def paper() -> dict[str, Any]:
    """The paper's tables (packaged copy; checked against ../shared when present)."""
    from blade_model.validation import paper_tables

    return paper_tables()


def shared_tables() -> dict[str, Any] | None:
    if SHARED_TABLES.is_file():
        data: dict[str, Any] = json.loads(SHARED_TABLES.read_text())
        return data
    return None


def _fingerprint(obj: object) -> str:
    return hashlib.sha256(pickle.dumps(obj)).hexdigest()


def _unchanged(name: str, obj: T) -> Iterator[T]:
    """Yield ``obj`` to the session; afterwards fail if a test changed it."""
    before = _fingerprint(obj)
    yield obj
    assert _fingerprint(obj) == before, (
        f"a test changed the shared fixture {name}: give that test a copy.deepcopy of it")


# --- the ATR plant and its designs (computed once per session) ---------------------------

@pytest.fixture(scope="session")
def atr_plant() -> Iterator[Plant]:
    from blade_model.blade import load_blade
    from blade_model.plant import build_plant

    yield from _unchanged("atr_plant", build_plant(load_blade("atr")))


def _design(plant: Plant, params: DesignParameters, name: str) -> Iterator[Design]:
    from blade_model.control import design

    yield from _unchanged(name, design(plant, params))


@pytest.fixture(scope="session")
def atr_design_default(atr_plant: Plant) -> Iterator[Design]:
    """ζs = 0, d = 0: 13 design modes, the blade's anti-aliasing filter, the controller model
    chosen automatically (every mode: the paper's 13-mode controller is unstable on the full
    plant at ζs = 0)."""
    from blade_model.control import DesignParameters

    yield from _design(atr_plant, DesignParameters(), "atr_design_default")


@pytest.fixture(scope="session")
def atr_design_paper(atr_plant: Plant) -> Iterator[Design]:
    """The paper's design: its 13-mode controller, no sensor filter, ζs = 0, d = 0 (exact for
    the reduced plant, unstable on the full one)."""
    from blade_model.control import DesignParameters

    yield from _design(atr_plant, DesignParameters.paper(), "atr_design_paper")


@pytest.fixture(scope="session")
def atr_design_zs008(atr_plant: Plant) -> Iterator[Design]:
    """ζs = 0.008, d = 0 (the paper's 13-mode controller is stable there)."""
    from blade_model.control import DesignParameters

    yield from _design(atr_plant, DesignParameters(structural_damping=0.008),
                       "atr_design_zs008")


@pytest.fixture(scope="session")
def atr_design_d1_zs008(atr_plant: Plant) -> Iterator[Design]:
    """Delay-aware: d = 1, ζs = 0.008 (the realtime loop's)."""
    from blade_model.control import DesignParameters

    yield from _design(atr_plant, DesignParameters(delay_steps=1, structural_damping=0.008),
                       "atr_design_d1_zs008")


# --- design files (cached across sessions) -----------------------------------------------

@pytest.fixture(scope="session", autouse=True)
def design_cache(request: pytest.FixtureRequest,
                 tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The design cache of the session: pytest's cache directory (a temporary one with
    ``-p no:cacheprovider``), also for every `blade` command and node the tests start
    ($BLADE_DESIGN_CACHE), so no test computes a design a previous session cached and none
    writes to the user's own cache."""
    cache = getattr(request.config, "cache", None)
    path = (Path(cache.mkdir("blade-designs")) if cache is not None
            else tmp_path_factory.mktemp("blade-designs"))
    os.environ["BLADE_DESIGN_CACHE"] = str(path)
    return path


def _design_file(request: pytest.FixtureRequest, cache: Path, params: DesignParameters,
                 design_fixture: str | None = None) -> Path:
    """``design_for("atr", params, cache)``; on an empty cache the session's own `Design` of
    these parameters (``design_fixture``), saved where `design_for` looks for it."""
    from blade_model.blade import load_blade
    from blade_model.control import digest
    from blade_model.designfile import design_for, save_design

    blade = load_blade("atr")
    path = cache / f"{digest(blade.digest(), params)}.npz"
    if design_fixture is not None and not path.is_file():
        des: Design = request.getfixturevalue(design_fixture)
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        save_design(des, blade, tmp)
        tmp.replace(path)
    return design_for("atr", params, cache)


@pytest.fixture(scope="session")
def atr_design_file_default(request: pytest.FixtureRequest, design_cache: Path) -> Path:
    """`atr_design_default` as a design file."""
    from blade_model.control import DesignParameters

    return _design_file(request, design_cache, DesignParameters(), "atr_design_default")


@pytest.fixture(scope="session")
def atr_design_file_paper(request: pytest.FixtureRequest, design_cache: Path) -> Path:
    """`atr_design_paper` as a design file."""
    from blade_model.control import DesignParameters

    return _design_file(request, design_cache, DesignParameters.paper(), "atr_design_paper")


@pytest.fixture(scope="session")
def atr_design_file_zs008(request: pytest.FixtureRequest, design_cache: Path) -> Path:
    """`atr_design_zs008` as a design file (the studies' design: tests/study)."""
    from blade_model.control import DesignParameters

    return _design_file(request, design_cache, DesignParameters(structural_damping=0.008),
                        "atr_design_zs008")


@pytest.fixture(scope="session")
def atr_design_file_d1_zs008(request: pytest.FixtureRequest, design_cache: Path) -> Path:
    """`atr_design_d1_zs008` as a design file (realtime runs)."""
    from blade_model.control import DesignParameters

    return _design_file(request, design_cache,
                        DesignParameters(delay_steps=1, structural_damping=0.008),
                        "atr_design_d1_zs008")


@pytest.fixture(scope="session")
def atr_design_file_d2_zs008(request: pytest.FixtureRequest, design_cache: Path) -> Path:
    """Delay-aware with d = 2, ζs = 0.008 as a design file (the multi-host realtime run's:
    see ``tests/nodes/test_multihost.py``); no session needs it as a `Design`."""
    from blade_model.control import DesignParameters

    return _design_file(request, design_cache,
                        DesignParameters(delay_steps=2, structural_damping=0.008))


@pytest.fixture(scope="session")
def atr_design_file_default_loaded(atr_design_file_default: Path) -> Iterator[DesignFile]:
    """The default design file as `load_design` reads it (what `run_direct` takes next to the
    nodes: the same arrays)."""
    from blade_model.designfile import load_design

    yield from _unchanged("atr_design_file_default_loaded", load_design(atr_design_file_default))
