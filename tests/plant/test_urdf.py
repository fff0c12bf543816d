"""One description: the shipped URDFs are the emitter's output, and viser reads them too."""

from __future__ import annotations

import numpy as np
import pytest

from plant import MODELS_DIR, ets_marse_urdf, param_tags, two_link_urdf
from plant.params import DEFAULT_ETS_MARSE


def test_shipped_urdfs_are_up_to_date() -> None:
    assert (MODELS_DIR / "ets_marse.urdf").read_text() == ets_marse_urdf()
    assert (MODELS_DIR / "two_link_seed.urdf").read_text() == two_link_urdf()


def test_urdf_carries_limits_efforts_and_inertials(ets) -> None:
    p = DEFAULT_ETS_MARSE
    assert np.allclose(np.degrees(ets.lower), p.lower_deg)
    assert np.allclose(np.degrees(ets.upper), p.upper_deg)
    assert np.allclose(ets.effort, p.effort_nm)
    assert np.allclose(np.degrees(ets.velocity_limit), p.velocity_deg_s)
    masses = [ets.model.inertias[i].mass for i in range(1, 8)]
    assert np.allclose(masses, [lk.mass for lk in p.links])


def test_every_parameter_has_a_source_tag() -> None:
    tags = param_tags(DEFAULT_ETS_MARSE)
    assert tags and all(t in {"seed", "E", "R", "E/R", "meta"} for t in tags.values())
    assert tags["d_e"] == "E" and tags["alpha_deg"] == "seed"


def test_yourdfpy_reads_the_same_robot(ets) -> None:
    yourdfpy = pytest.importorskip("yourdfpy")
    u = yourdfpy.URDF.load(str(MODELS_DIR / "ets_marse.urdf"), load_meshes=False)
    names = u.actuated_joint_names
    assert names == [f"J{i}" for i in range(1, 8)]
    lo = [u.joint_map[n].limit.lower for n in names]
    assert np.allclose(lo, ets.lower)
    q = np.radians([10, 50, -20, 70, 30, -10, 20])
    u.update_cfg(q)
    t = u.get_transform("handle", "world")
    assert np.allclose(t[:3, 3], ets.fk(q), atol=1e-9)


def test_viser_loads_the_urdf() -> None:
    viser = pytest.importorskip("viser")
    from viser.extras import ViserUrdf

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        urdf = ViserUrdf(server, MODELS_DIR / "ets_marse.urdf", root_node_name="/arm")
        lo, _hi = zip(*urdf.get_actuated_joint_limits().values(), strict=True)
        assert len(lo) == 7
        urdf.update_cfg(np.radians([10, 50, -20, 70, 30, -10, 20]))
    finally:
        server.stop()
