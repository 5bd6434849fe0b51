"""A design file that is not one is refused with one line naming the file and what is wrong —
before any array is decompressed when its entries declare more than a design can hold."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from blade_model.control import Design
from blade_model.designfile import (
    ARRAYS,
    FORMAT,
    MAX_ENTRY_BYTES,
    DesignFileError,
    design_meta,
    load_design,
    save_design,
)
from blade_model.plant import Plant
from tests.commands import BLADE


def _meta(**params: object) -> np.ndarray:  # type: ignore[type-arg]
    return np.array(json.dumps({"format": FORMAT, "params": params}))


def _arrays() -> dict[str, np.ndarray]:  # type: ignore[type-arg]
    return {k: np.eye(2) for k in ARRAYS}


@pytest.fixture(scope="module")
def bad(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad-designs")
    files = {n: d / f"{n}.npz" for n in ("empty", "truncated", "meta_not_json", "meta_list",
                                          "unknown", "negative_rate", "bomb", "liar")}
    np.savez(files["empty"])
    ok = d / "ok.npz"
    np.savez(ok, meta=_meta(), Ad=np.eye(3))
    data = ok.read_bytes()
    files["truncated"].write_bytes(data[: len(data) // 2])
    np.savez(files["meta_not_json"], meta=np.array("{not json"))
    np.savez(files["meta_list"], meta=np.array("[1, 2]"))
    np.savez(files["unknown"], meta=_meta(bogus=1), **_arrays())
    np.savez(files["negative_rate"], meta=_meta(rate_hz=-1000.0), **_arrays())
    # 276 MB of zeros in a few hundred kB: more than one entry may declare
    np.savez_compressed(files["bomb"], meta=_meta(), Ad=np.zeros(MAX_ENTRY_BYTES // 8 + 10**6))
    header = io.BytesIO()  # an array header claiming 80 GB in a few bytes
    np.lib.format.write_array_header_1_0(
        header, {"descr": "<f8", "fortran_order": False, "shape": (10**10,)})
    meta = io.BytesIO()
    np.save(meta, _meta())
    with zipfile.ZipFile(files["liar"], "w") as z:
        z.writestr("meta.npy", meta.getvalue())
        z.writestr("Ad.npy", header.getvalue() + b"\0" * 64)
    return files


@pytest.mark.parametrize(("name", "says"), [
    ("empty", "key 'meta' missing"), ("truncated", "not a design file"),
    ("meta_not_json", "key 'meta': not JSON"), ("meta_list", "key 'meta': expected a JSON"),
    ("unknown", "key 'params.bogus': not a design parameter"),
    ("negative_rate", "rate_hz=-1000.0 is out of range"),
    ("bomb", f"declares {MAX_ENTRY_BYTES + 8 * 10**6 + 128} bytes uncompressed"),
    ("liar", "claims a (10000000000,)")])
def test_a_bad_design_file_is_one_error_naming_it(bad: dict[str, Path], name: str, says: str
                                                  ) -> None:
    with pytest.raises(DesignFileError) as err:
        load_design(bad[name])
    text = str(err.value)
    assert str(bad[name]) in text
    assert says in text
    assert "\n" not in text
    if name in ("bomb", "liar", "empty", "truncated"):
        with pytest.raises(DesignFileError):
            design_meta(bad[name])


@pytest.mark.multiprocess
def test_blade_loop_and_a_node_refuse_it_in_one_line_exit_2(bad: dict[str, Path]) -> None:
    env = {**os.environ, "ROS_DOMAIN_ID": str(150 + os.getpid() % 50),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    runs = [[BLADE, "loop", "--design", str(bad["bomb"]),
             "--in-process", "--duration", "0.1"],
            [sys.executable, "-m", "blade_sim_node.main", "--ros-args", "-p",
             f"design_file:={bad['unknown']}", "-p", "authenticate:=false"]]
    for cmd in runs:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env,
                             check=False)
        lines = [ln for ln in res.stderr.splitlines() if ln.strip() and "[WARN]" not in ln]
        assert res.returncode == 2, res.stderr
        assert "Traceback" not in res.stderr
        assert len(lines) == 1, res.stderr
        assert "not a design" in lines[0]


def test_design_file_roundtrip(atr_design_paper: Design, atr_plant: Plant, tmp_path: Path) -> None:
    des = atr_design_paper
    path = save_design(des, atr_plant.blade, tmp_path / "atr.npz")
    loaded = load_design(path)
    assert loaded.digest == des.digest
    assert loaded.blade.digest() == atr_plant.blade.digest() == des.blade_digest
    assert loaded.params == des.params
    np.testing.assert_array_equal(loaded.K, des.K)
    np.testing.assert_array_equal(loaded.M, des.M)
    assert loaded.classes == des.kept.classes
    bad = tmp_path / "bad.npz"
    np.savez(bad, K=des.K)
    with pytest.raises(DesignFileError, match="'meta' missing"):
        load_design(bad)
    with pytest.raises(DesignFileError, match="no such design file"):
        load_design(tmp_path / "missing.npz")
