"""jg.simulate: MuJoCo's verdict on grasps, from cases built by hand and from the algorithms.

Nothing here asks jaxgrasp whether a grasp is force closure to decide what MuJoCo should say,
except the discrimination test, which compares the two on purpose.
"""

import json
import subprocess
import sys

import numpy as np
import pytest

import jaxgrasp as jg

pytest.importorskip("mujoco")
pytest.importorskip("coacd")

FORCES = slice(0, 6)  # the first six disturbances are forces, the last six torques


def box_pair(box):
    """Two points of the box's large faces near their centres, on a line through the centre."""
    p = box.points
    top = np.flatnonzero(box.normals[:, 2] < -0.99)
    bottom = np.flatnonzero(box.normals[:, 2] > 0.99)
    near = top[np.argsort(np.linalg.norm(p[top, :2], axis=1))[:20]]
    gap = np.linalg.norm(p[near][:, None] + p[bottom][None], axis=-1)
    i, j = np.unravel_index(np.argmin(gap), gap.shape)
    return [int(near[i]), int(bottom[j])]


FRICTION = jg.ContactModel(3, mu=0.5)


def test_two_opposite_frictional_fingers_hold_the_box_against_forces(box):
    sim = jg.simulate(box, FRICTION, [box_pair(box)], units="mm")
    assert sim.held[0, FORCES].all(), sim.shift
    assert np.all(sim.shift[0, FORCES] < 1.0)  # mm, under a 1 N push
    # Point contacts have no torsional friction: the box spins about the line through the two
    # fingers (a two-finger grasp is not force closure with point contacts).
    assert not sim.success[0]
    assert np.nanmax(sim.contact_error) < 2.0


def test_without_friction_the_box_slips(box):
    sim = jg.simulate(box, FRICTION, [box_pair(box)], mu_sim=0.0, units="mm")
    assert not sim.held[0, FORCES].any()


def test_one_finger_pushes_the_box_away(box):
    sim = jg.simulate(box, FRICTION, [box_pair(box)[:1]], units="mm")
    assert not sim.held.any()


def test_same_shift_and_turn_alone_or_in_a_batch(box):
    model = jg.ContactModel(4, mu=0.5)
    grasps = jg.find_fc_grasps(box, model, restarts=3, seed=0).grasps
    batch = jg.simulate(box, model, grasps, units="mm")
    again = jg.simulate(box, model, grasps, units="mm")
    np.testing.assert_array_equal(batch.shift, again.shift)
    alone = jg.simulate(box, model, grasps[1], units="mm")
    np.testing.assert_array_equal(alone.shift[0], batch.shift[1])
    np.testing.assert_array_equal(alone.turn[0], batch.turn[1])


def test_final_grasps_hold_more_often_than_random_ones(box):
    model = jg.ContactModel(4, mu=0.5)
    res = jg.synthesize(box, model, restarts=6, seed=0, strategy="first")
    rng = np.random.default_rng(0)
    random = np.array([rng.choice(box.n_points, 4, replace=False) for _ in range(12)])
    random = random[~jg.is_force_closure(box, model, random)][:6]
    final = jg.simulate(box, model, res.opt.grasps, units="mm")
    other = jg.simulate(box, model, random, units="mm")
    assert final.held.mean() > other.held.mean() + 0.3


def test_units_are_guessed_with_a_warning(box):
    with pytest.warns(jg.UnitsWarning, match="millimetres"):
        sim = jg.simulate(box, FRICTION, [box_pair(box)])
    assert sim.settings["units"] == "mm" and sim.settings["scale_to_m"] == 1e-3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(mu_sim=-0.1), "mu_sim must be"),
        (dict(units="inch"), "units must be m or mm"),
        (dict(grasps=[[0, 10**6]]), "out of range"),
        (dict(grasps=[[]]), "integer point indices"),
    ],
)
def test_bad_input(box, kwargs, message):
    grasps = kwargs.pop("grasps", [box_pair(box)])
    with pytest.raises(jg.InputError, match=message):
        jg.simulate(box, FRICTION, grasps, **kwargs)


def test_a_point_cloud_has_nothing_to_collide(box):
    cloud = jg.GraspObject.from_points(box.points, box.normals, box.center)
    with pytest.raises(jg.InputError, match="point cloud"):
        jg.simulate(cloud, FRICTION, [box_pair(box)])


def test_simulate_command(tmp_path, box):
    model = jg.ContactModel(4, mu=0.5)
    res = jg.synthesize(box, model, restarts=2, seed=0, strategy="first")
    path = tmp_path / "box.json"
    res.save(path)
    out = tmp_path / "sim.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxgrasp",
            "simulate",
            str(path),
            "--units",
            "mm",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    doc = json.loads(out.read_text())
    assert doc["simulation"]["settings"]["mu_sim"] == 0.5
    direct = jg.simulate(box, model, res.opt.grasps, units="mm")
    for r, run in enumerate(doc["runs"]):
        assert run["simulation"]["shift"] == direct.shift[r].tolist()
    for args, message in [
        (["--which", "middle"], "invalid choice"),
        (["--mu-sim", "-1"], "mu_sim must be"),
    ]:
        bad = subprocess.run(
            [sys.executable, "-m", "jaxgrasp", "simulate", str(path), *args, "--out", str(out)],
            capture_output=True,
            text=True,
        )
        assert bad.returncode == 2 and message in bad.stderr
        assert bad.stderr.strip().count("\n") == 0


def test_without_the_extra_the_error_names_it(box, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # import mujoco now raises ImportError
    with pytest.raises(jg.InputError, match=r'pip install -e "\.\[sim\]"'):
        jg.simulate(box, FRICTION, [box_pair(box)], units="mm")


def test_simulate_command_on_a_result_without_grasps(tmp_path, box):
    res = jg.synthesize(box, jg.ContactModel(7), restarts=1, seed=0)
    doc = res.to_dict()
    doc["runs"][0]["found"] = False
    path = tmp_path / "none.json"
    path.write_text(json.dumps(doc))
    done = subprocess.run(
        [sys.executable, "-m", "jaxgrasp", "simulate", str(path), "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2 and "nothing to simulate" in done.stderr


def test_sweep_with_simulation_and_its_figure(tmp_path):
    pytest.importorskip("pyarrow")
    pytest.importorskip("matplotlib")
    cells = jg.sweep_grid(["box"], ["4:0.5:8"], ["first"], "0:1", 2, simulate=True)
    assert cells[0].name.endswith("_sim")
    with pytest.warns(jg.UnitsWarning):
        table = jg.sweep(cells, tmp_path / "sweep", progress=False)
    success = table.column("sim_success").to_pylist()
    held = table.column("sim_held").to_pylist()
    assert len(success) == 2 and all(s is not None for s in success)
    assert all(0 <= h <= 1 for h in held) and all(s == (h == 1) for s, h in zip(success, held))
    paths = jg.plot_results(tmp_path / "sweep", tmp_path / "figures")
    assert any(p.endswith("simulation.png") for p in paths)
