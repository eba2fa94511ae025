"""3-D localization over the window (issue 24): the surface tolerance, determinability, priors and the compiled
kernels against their references.  Lean: a few runs per case (the measurement script and the bench measure rates)."""

import dataclasses
import json

import numpy as np
import pytest

from impactid.comparison.metrics import estimator_metrics
from impactid.comparison.runner import _score_impact
from impactid.estimators import make
from impactid.identification import StageConfig, analyze, identify_log, spatial, window
from impactid.identification.window import ForceModel, Kinematics, SpatialPrior
from impactid.model import nominal_model
from impactid.model.geometry import robot_surfaces
from impactid.plant import random_scenario, simulate
from impactid.plant.scenario import CONTACT_CONE_DEG
from impactid.robots import get_robot


# ------------------------------------------------------------------------------------- kernels
def test_closest_point_kernel_equals_reference_and_trimesh():
    import trimesh

    surface = robot_surfaces("iiwa")[6]
    rng = np.random.default_rng(0)
    near, _, _ = surface.sample(rng, 20)
    points = np.vstack([near + rng.normal(scale=0.004, size=near.shape), rng.normal(scale=0.08, size=(20, 3))])
    _, ref_dist, _ = trimesh.proximity.closest_point(surface.mesh, points)
    for p, d in zip(points, ref_dist):
        fast, normal, signed = surface.closest(p)
        slow, _, signed_ref = surface.closest_reference(p)
        assert abs(abs(signed) - d) <= 1e-12 and abs(abs(signed_ref) - d) <= 1e-12
        np.testing.assert_allclose(fast, slow, atol=1e-12)
        assert abs(np.linalg.norm(normal) - 1.0) <= 1e-9
    # a point pushed out along a face's normal is that far outside, and the face's normal is returned
    point, normal, face = surface.sample(rng, 1)
    out, n_out, signed = surface.closest(point[0] + 0.003 * normal[0])
    assert abs(signed - 0.003) <= 1e-9 or abs(signed) < 0.003  # a nearer face of a concave corner may win
    assert signed > 0


def test_scan_and_fit_kernels_equal_their_numpy_forms():
    from impactid.identification.window_kernel import scan_points, tick_system

    model = nominal_model("iiwa")
    rng = np.random.default_rng(1)
    kin = Kinematics.of(model, rng.uniform(-1, 1, (9, 7)), 6)
    local = rng.normal(scale=0.05, size=(500, 3))
    tau, weights = rng.normal(size=(9, 7)), rng.uniform(1, 10, 7)
    chi_np, f_np = window.scan(kin, local, tau, weights)
    chi_jit, f_jit = scan_points(kin.rot, kin.frame, local, tau, weights, 4)
    np.testing.assert_allclose(chi_jit, chi_np, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f_jit, f_np[4], rtol=1e-8, atol=1e-9)
    point = local[0]
    forces, chi, hess, grad, rank = tick_system(kin.rot, kin.frame, point, tau, weights)
    f_ref, res, _, _, _ = window._tick_solve(kin, point, tau, weights, ForceModel(), None)
    np.testing.assert_allclose(forces, f_ref, rtol=1e-9, atol=1e-9)
    assert abs(chi - np.sum(res**2)) <= 1e-9 * chi and np.all(rank == 3)
    # the variable-projection gradient is exact: d chi / dp = 2 g (finite differences)
    eps = 1e-7
    fd = [(tick_system(kin.rot, kin.frame, point + eps * e, tau, weights)[1]
           - tick_system(kin.rot, kin.frame, point - eps * e, tau, weights)[1]) / (2 * eps) for e in np.eye(3)]
    np.testing.assert_allclose(fd, 2 * grad, rtol=1e-5)


def test_small_array_helpers_equal_numpy_bit_for_bit():
    from impactid.util.small import cross3, median0

    rng = np.random.default_rng(4)
    for shape in [(1, 3), (2, 3), (7, 3), (24, 3), (5,), (6,), (24, 6)]:
        x = rng.normal(size=shape)
        assert np.array_equal(median0(x), np.median(x, axis=0)), shape
    a, b = rng.normal(size=(24, 3)), rng.normal(size=(24, 3))
    assert np.array_equal(cross3(a, b), np.cross(a, b)) and np.array_equal(cross3(a[0], b[0]), np.cross(a[0], b[0]))


def test_compiled_point_fit_equals_its_numpy_form():
    """The whole Gauss-Newton fit in one compiled call takes the numpy loop's steps: from starts on and off the
    mesh (near faces and every face), the same point, forces, misfits and mesh offset."""
    model = nominal_model("iiwa")
    rng = np.random.default_rng(2)
    q, tau, _, point, normal, surface = _synthetic_window(model, 7, rng, rows=24, offset=0.002)
    kin = Kinematics.of(model, q, 7)
    tau = tau + rng.normal(scale=0.05, size=tau.shape)
    weights = np.full(7, 20.0)
    starts = [point, point + 0.01 * normal, point + rng.normal(scale=0.03, size=3)] + list(
        surface.vertices[rng.integers(len(surface.vertices), size=5)])
    for start in starts:
        fast = window.fit_point(kin, surface, start, tau, weights, 0.005)
        slow = window.fit_point(kin, surface, start, tau, weights, 0.005, kernel=False)
        np.testing.assert_allclose(fast.local, slow.local, atol=1e-8)
        np.testing.assert_allclose(fast.forces, slow.forces, rtol=1e-7, atol=1e-7)
        np.testing.assert_allclose(fast.normal, slow.normal, atol=1e-7)
        for name in ("chi2", "cost", "chi2_on_mesh", "offset_m", "dof"):
            assert getattr(fast, name) == pytest.approx(getattr(slow, name), rel=1e-7, abs=1e-10), name
    # started at the true point of a noise-free window, the fit stays there
    q, tau, _, point, normal, surface = _synthetic_window(model, 7, rng, rows=24, offset=0.002)
    fit = window.fit_point(Kinematics.of(model, q, 7), surface, point, tau, np.full(7, 20.0), 0.005)
    assert np.linalg.norm(fit.local - (point + 0.002 * normal)) < 1e-3


def test_candidates_stop_at_the_last_link_given():
    """The mismatch residual of the contacts before a force/torque sensor has none beyond it: with ``last_link``
    no candidate, seed or explaining link lies past it (a link-7 contact's torques, searched on links 4-5, are
    not claimed on link 7), while without it the contact is found on link 7."""
    model = nominal_model("iiwa")
    rng = np.random.default_rng(5)
    q, tau, _, point, normal, surface = _synthetic_window(model, 7, rng, rows=30)
    tau = tau + rng.normal(scale=0.02, size=tau.shape)
    config = spatial.SpatialConfig()
    scale = np.full(7, 0.1)
    free = spatial.identify(model, 6, q, tau, None, scale, config, level=np.full(7, 0.02))
    assert free.status == "identified" and free.link == 7
    bounded = spatial.identify(model, 4, q, tau, None, scale, config, level=np.full(7, 0.02), last_link=5)
    assert bounded.link <= 5 and all(k <= 5 for k in bounded.links_explaining)
    assert bounded.status != "identified" or bounded.link <= 5


def test_compiled_lines_of_action_equal_their_numpy_form():
    """The wrench per row and its line, and each link's meeting point, direction and spread of the lines, equal
    the numpy formulas (J J^T w = J tau; f x m / |f|^2; the projectors' least squares)."""
    from impactid.identification.window_kernel import meeting_in_frame, wrench_lines

    model = nominal_model("iiwa")
    rng = np.random.default_rng(3)
    q, tau, force, point, normal, surface = _synthetic_window(model, 7, rng, rows=24)
    rot, origin = model.link_pose(q, 7)
    frame = model.frame_jacobian(q, 7)
    cond, f, points, dirs, keep = wrench_lines(frame, tau, origin, 7, 3)
    normal_eq = np.einsum("rim,rjm->rij", frame, frame)
    w = np.linalg.solve(normal_eq, np.einsum("rim,rm->ri", frame, tau)[..., None])[..., 0]
    eig = np.linalg.eigvalsh(normal_eq[::3])
    assert cond == pytest.approx(np.median(np.sqrt(eig[:, 0] / eig[:, -1])), rel=1e-9)
    assert keep.all()
    np.testing.assert_allclose(f, w[:, :3], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(f, force, rtol=1e-6)  # the wrench's force is the contact's
    np.testing.assert_allclose(points, origin + np.cross(w[:, :3], w[:, 3:]) / np.sum(w[:, :3] ** 2, axis=1)[:, None],
                               atol=1e-9)
    center, u, spread = meeting_in_frame(rot, origin, points, dirs)
    pts = np.einsum("rji,rj->ri", rot, points - origin)
    lds = np.einsum("rji,rj->ri", rot, dirs)
    ref_center, ref_u = spatial._meeting(pts, lds)  # noqa: SLF001 - the numpy form
    np.testing.assert_allclose(center, ref_center, atol=1e-9)
    np.testing.assert_allclose(u, ref_u, atol=1e-12)
    rel = center - pts
    lateral = rel - np.einsum("ri,ri->r", rel, lds)[:, None] * lds
    assert spread == pytest.approx(np.sqrt(np.mean(np.sum(lateral**2, axis=1))), rel=1e-9, abs=1e-12)
    # in the link's frame every line passes through the contact point: they meet there
    assert spread < 1e-6 and np.linalg.norm(np.cross(point - center, u)) < 1e-6


# ------------------------------------------------------------------------------ determinability
def _synthetic_window(model, link, rng, rows=30, turn=0.3, offset=0.0):
    """Poses of a moving arm, a point ``offset`` m outside the mesh of ``link`` (along its face's normal), a pushing
    force of fixed world direction and its exact joint torques."""
    spec = get_robot(model.robot)
    q0 = spec.home_pose() + rng.uniform(-0.4, 0.4, model.n_joints)
    q = q0 + np.linspace(0, 1, rows)[:, None] * rng.uniform(-turn, turn, model.n_joints)
    surface = robot_surfaces(spec)[link - 1]
    point, normal, _ = surface.sample(rng, 1)
    rot, _ = model.link_pose(q[rows // 2], link)
    force = 120.0 * np.linspace(0.9, 1.0, rows)[:, None] * -(rot @ normal[0])
    true = point[0] + offset * normal[0]
    tau = np.array([model.point_jacobian(q[k], link, model.world_point(q[k], link, true)).T @ force[k]
                    for k in range(rows)])
    return q, tau, force, point[0], normal[0], surface


def test_determinability_matches_a_monte_carlo_of_the_fit():
    """The predicted point uncertainty against the spread of the fitted point over draws of exactly the noise it
    assumes: a bias per joint over the window, white noise per tick, and the real surface off the mesh by the
    surface prior's spread (tolerance / 2) along the normal."""
    model = nominal_model("iiwa")
    rng = np.random.default_rng(5)
    q, tau, force, local, normal, surface = _synthetic_window(model, 7, rng)
    sigma = np.array([0.3, 0.5, 0.3, 0.3, 0.1, 0.1, 0.05])
    tolerance = 0.004
    kin = Kinematics.of(model, q, 7)
    det = window.determinability(kin, local, normal, force, 1.0 / sigma, tolerance, 0.02, 0.25)
    assert det.determined and 0 < det.point_std_m < 0.02
    errors, force_errors = [], []
    for _ in range(200):
        offset = rng.normal() * tolerance / 2
        true = local + offset * normal
        _, exact, _, _, _, _ = _synthetic_window_at(model, q, force, true)
        noisy = exact + rng.normal(size=7) * sigma + rng.normal(size=tau.shape) * sigma
        fit = window.fit_point(kin, surface, local, noisy, 1.0 / sigma, tolerance)
        errors.append(kin.rot[15] @ (fit.local - true))
        force_errors.append(fit.forces[15] - force[15])
    rms = float(np.sqrt(np.mean(np.sum(np.square(errors), axis=1))))
    assert 0.7 * det.point_std_m <= rms <= 1.3 * det.point_std_m, (rms, det.point_std_m)
    rms_f = float(np.sqrt(np.mean(np.sum(np.square(force_errors), axis=1)))) / np.linalg.norm(force[15])
    assert 0.7 * det.force_std <= rms_f <= 1.3 * det.force_std, (rms_f, det.force_std)


def _synthetic_window_at(model, q, force, local, link=7):
    tau = np.array([model.point_jacobian(q[k], link, model.world_point(q[k], link, local)).T @ force[k]
                    for k in range(len(q))])
    return q, tau, force, local, None, None


def test_three_joints_never_determine_a_free_force_contact_but_a_known_direction_does():
    model = nominal_model("iiwa")
    rng = np.random.default_rng(2)
    q, tau, force, local, normal, _ = _synthetic_window(model, 3, rng, turn=0.5)
    kin = Kinematics.of(model, q, 3)
    weights = 1.0 / np.full(7, 0.05)
    free = window.determinability(kin, local, normal, force, weights, 0.005, 0.02, 0.25)
    assert not free.determined and free.point_std_m == np.inf and "singular" in free.reason
    known = ForceModel.of(SpatialPrior(direction=tuple(force[0] / np.linalg.norm(force[0]))), None, None)
    told = window.determinability(kin, local, normal, force, weights, 0.005, 0.02, 0.25, known)
    assert np.isfinite(told.point_std_m) and told.point_std_m < free.point_std_m


# ------------------------------------------------------------------------------ surface tolerance
def _off_mesh_run(robot, link, seed, kind, offset, force=(60.0, 150.0)):
    """An ideal run whose contact lies ``offset`` m outside the link's mesh: along the face's normal
    (``kind="normal"``) or on the link's convex hull (``kind="hull"``, drawn where the hull is at most ``offset``
    from the mesh).  Returns the log and the contact's distance from the mesh (m)."""
    import trimesh

    spec = get_robot(robot)
    rng = np.random.default_rng([seed, link, 24])
    scenario = random_scenario(rng, link=link, robot=spec, force_range=force, profiles=("rectangular",))
    imp = scenario.impacts[0]
    surface = robot_surfaces(spec)[link - 1]
    model = nominal_model(spec)
    q_hit = scenario.trajectory.evaluate(imp.t_start + imp.duration / 2)[0][0]
    if kind == "normal":
        point, normal, _ = surface.sample(rng, 1)
        point, normal = point[0] + offset * normal[0], normal[0]
    else:
        hull = surface.mesh.convex_hull
        for _ in range(200):
            pts, faces = trimesh.sample.sample_surface(hull, 1, seed=int(rng.integers(2**31)))
            gap = surface.closest(pts[0])[2]
            if 0.5e-3 <= gap <= offset:
                point, normal = pts[0], hull.face_normals[faces[0]]
                break
        else:
            pytest.skip("no hull point within the offset")
    rot, _ = model.link_pose(q_hit, link)
    inward = -(rot @ normal)
    helper = np.array([1.0, 0.0, 0.0]) if abs(inward[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(inward, helper)
    e1 /= np.linalg.norm(e1)
    tilt = np.radians(rng.uniform(0, CONTACT_CONE_DEG))
    direction = np.cos(tilt) * inward + np.sin(tilt) * e1
    imp = dataclasses.replace(imp, point=tuple(float(x) for x in point), direction=tuple(float(x) for x in direction))
    log = simulate(dataclasses.replace(scenario, impacts=(imp,)), np.random.default_rng([seed, 25]))
    return log, float(surface.closest(point)[2])


def _identify_raw(log, model, config=None, estimator="direct"):
    """The stage over an estimator's residual of the log as recorded (identify_log's glitch repair would take a
    250 N impact's own acceleration step on an ideal log for a sensor spike), thresholds and error level from
    its first 0.25 s."""
    from impactid.identification import calibrate_thresholds
    from impactid.identification.detect import DetectorConfig

    est = make(estimator).reset(model, log.dt)
    residual = est.run(log.without_truth().readonly())
    n_cal = int(round(0.25 / log.dt))
    thr = calibrate_thresholds(residual[:n_cal], DetectorConfig())
    events = analyze(residual, log.q, model, log.t, thr, config=config, delay_s=est.residual_delay(),
                     residual_std=np.sqrt(np.mean(residual[:n_cal] ** 2, axis=0)))
    return events[0]


@pytest.mark.parametrize("kind", ["hull", "normal"])
def test_contacts_off_the_mesh_within_the_tolerance_are_claimed_on_distal_links(kind):
    """Ideal data, exact model: a contact up to the tolerance off the mesh on a link with >= 6 joints upstream is
    claimed, within its offset + 3 mm; never refused for its misfit."""
    robot = "iiwa"
    tolerance = get_robot(robot).surface_tolerance_m
    model = nominal_model(robot)
    claims = runs = 0
    for link in (6, 7):
        for seed in range(3):
            offset = tolerance if kind == "hull" else (0.002, 0.005, tolerance)[seed]
            log, gap = _off_mesh_run(robot, link, seed, kind, offset)
            if not _oracle_holds(log, model):
                continue  # PyBullet clamped a joint's velocity (the light iiwa wrist spun up): no exact truth
            event = _identify_raw(log, model)
            assert event.detected and event.surface_tolerance_m == tolerance
            runs += 1
            if event.status != "identified":
                # refused: never because the point is off the mesh, always with its reason
                assert event.reason and "beyond the surface tolerance" not in event.reason
                assert "no single contact explains" not in event.reason, event.reason
                continue
            claims += 1
            error = np.linalg.norm(event.point - log.contact_point[event.point_sample])
            assert event.link == link and error <= gap + 0.003, (link, seed, error, gap, event.reason)
    assert runs >= 4 and claims >= runs - 1


def _oracle_holds(log, model):
    residual = make("direct").reset(model, log.dt).run(log.without_truth().readonly())
    return float(np.abs(residual - log.tau_ext).max()) <= 1e-6


def test_a_contact_far_off_the_mesh_is_not_claimed_as_on_it():
    robot = "iiwa"
    tolerance = get_robot(robot).surface_tolerance_m
    model = nominal_model(robot)
    for seed in range(2):
        log, gap = _off_mesh_run(robot, 7, seed, "normal", 5 * tolerance)
        event = _identify_raw(log, model)
        if event.status == "identified":  # only where the data put the point where it is
            assert np.linalg.norm(event.point - log.contact_point[event.point_sample]) <= 0.01
        else:
            assert event.reason


def test_the_tolerance_is_a_config_parameter_and_says_when_it_decided():
    robot = "iiwa"
    model = nominal_model(robot)
    log, gap = _off_mesh_run(robot, 7, 1, "normal", 0.006)
    tight = StageConfig(spatial=spatial.SpatialConfig(surface_tolerance_m=0.0005))
    loose = StageConfig(spatial=spatial.SpatialConfig(surface_tolerance_m=0.008))
    a = _identify_raw(log, model, tight)
    b = _identify_raw(log, model, loose)
    assert a.surface_tolerance_m == 0.0005 and b.surface_tolerance_m == 0.008
    assert a.status != "identified" or np.linalg.norm(a.point - log.contact_point[a.point_sample]) <= 0.01
    if b.status == "identified" and b.reason:
        assert "tolerance" in b.reason
    with pytest.raises(ValueError, match="surface tolerance"):
        spatial.SpatialConfig(surface_tolerance_m=-1.0)


# --------------------------------------------------------------------- the event and the bench
def _impact(robot, link, seed, force=(150.0, 250.0), sensors="ideal"):
    rng_s, rng_n = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, link, 31]).spawn(2))
    scenario = random_scenario(rng_s, link=link, robot=robot, force_range=force, sensors=sensors)
    return simulate(scenario, rng_n), scenario


def test_events_and_records_carry_both_views_of_determinability():
    model = nominal_model("iiwa")
    level = np.full(7, 0.05)
    thr = np.ones(7)
    seen = {True: 0, False: 0}
    for link, seed in ((7, 0), (7, 1), (2, 0)):
        log, scenario = _impact("iiwa", link, seed)
        est = make("direct").reset(model, log.dt)
        residual = est.run(log.without_truth().readonly())
        events = analyze(residual, log.q, model, log.t, thr, residual_std=level)
        event = events[0]
        assert event.determinability is not None
        d = event.to_dict(planar=False)
        for key in ("determinable", "point_std_m", "force_std_rel", "conditioning", "determinability_reason",
                    "surface_offset_m", "surface_tolerance_m", "links_explaining", "misfit"):
            assert key in d, key
        json.dumps(d)
        rec = _score_impact("direct", "joint_torque", residual, log, events, scenario, thr, False, model=model,
                            level=level)
        for key in ("determinable", "determinable_point_std_m", "link_determinable", "determinable_reason",
                    "stage_determinable"):
            assert key in rec, key
        seen[bool(rec["determinable"])] += 1
        if link == 2:  # two joints: no motion determines a free force's point
            assert not rec["determinable"] and not event.determinable and event.status != "identified"
        if event.status == "identified":
            assert event.determinable and rec["claim_error_m"] <= 0.05
    assert seen[False] >= 1


def test_metrics_count_determinable_claimed_and_right_per_link():
    recs = [
        {"impact_link": 7, "valid_detection": True, "detectable": True, "determinable": True, "isolated_correctly": True,
         "claim_error_m": 0.004, "point_error_m": 0.004, "force_error_pct": 1.0, "direction_error_deg": 0.5,
         "status": "identified", "stage_determinable": True},
        {"impact_link": 7, "valid_detection": True, "detectable": True, "determinable": True, "isolated_correctly": False,
         "status": "ambiguous", "stage_determinable": False},
        {"impact_link": 2, "valid_detection": True, "detectable": True, "determinable": False,
         "isolated_correctly": True, "status": "isolated", "stage_determinable": False},
        {"impact_link": 2, "valid_detection": True, "detectable": True, "determinable": False,
         "isolated_correctly": False, "claim_error_m": 0.09, "status": "identified", "stage_determinable": True},
    ]
    for r in recs:
        r.update(detection_delay_ms=5.0, link_observable=True)
    out = estimator_metrics(recs, [], "joint_torque", 1.0, 7, planar=False)
    assert out["determinable"]["k"] == 2 and out["determinable"]["n"] == 4
    assert out["claimed_determinable"]["k"] == 1 and out["claimed_determinable"]["n"] == 2
    assert out["right_link_determinable"]["k"] == 1
    assert out["claim_error_determinable_m"]["median"] == pytest.approx(0.004)
    assert out["claim_error_non_determinable_m"]["p95"] == pytest.approx(0.09)
    assert out["claimed_all"]["k"] == 2 and out["claimed_all"]["n"] == 4
    assert out["stage_agrees"]["k"] == 2  # the first and the third
    assert out["per_link"]["7"]["determinable"] == 2 and out["per_link"]["7"]["claimed_determinable"] == 1
    assert out["per_link"]["2"]["right_link_determinable"] is None or out["per_link"]["2"]["determinable"] == 0


# ------------------------------------------------------------------------------------------ priors
def test_a_known_direction_and_a_region_determine_a_low_link_contact():
    """Link 4 of the iiwa: four joints cannot fix a free force and its point over a short window.  A known force
    direction fixes the force's line (a force's torques do not move when its point slides along its own line, so
    the surface must pick the crossing, and the mesh's far wall is a second crossing); a region of the link (the
    user knows which side was hit) picks it."""
    model = nominal_model("iiwa")
    rng = np.random.default_rng(7)
    hits = runs = 0
    for seed in range(4):
        log, scenario = _impact("iiwa", 4, seed, force=(200.0, 250.0))
        imp = scenario.impacts[0]
        level = np.full(7, 0.05)
        free = identify_log(log, make("direct"), model, residual_std=level).first
        assert free.status != "identified" or np.linalg.norm(free.point - log.contact_point[free.point_sample]) <= 0.05
        centre = np.asarray(imp.point) + rng.normal(scale=0.01, size=3)
        prior = SpatialPrior(direction=imp.direction, cone_deg=0.0, link=4, region=tuple(centre), region_radius_m=0.05)
        told = identify_log(log, make("direct"), model, residual_std=level, spatial_prior=prior).first
        assert told.prior and "force along" in told.prior and "within 5 cm" in told.prior
        runs += 1
        if told.status == "identified":
            hits += 1
            assert told.link == 4
            assert np.linalg.norm(told.point - log.contact_point[told.point_sample]) <= 0.02
        else:
            assert told.reason
    assert hits >= runs // 2


def test_bad_priors_are_refused_with_their_reason():
    with pytest.raises(ValueError, match="direction"):
        SpatialPrior(direction=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="cone"):
        SpatialPrior(direction=(1.0, 0.0, 0.0), cone_deg=95.0)
    with pytest.raises(ValueError, match="region needs its link"):
        SpatialPrior(region=(0.0, 0.0, 0.0))
    log, _ = _impact("iiwa", 7, 0)
    with pytest.raises(ValueError, match="prior link 9"):
        identify_log(log, make("direct"), nominal_model("iiwa"), spatial_prior=SpatialPrior(link=9))


def test_compiled_cone_fit_equals_its_numpy_form():
    model = nominal_model("iiwa")
    rng = np.random.default_rng(4)
    q = rng.uniform(-1, 1, 7)
    surface = robot_surfaces("iiwa")[5]
    local, normals, _ = surface.sample(rng, 60)
    tau, weights = rng.normal(size=7) * 5, rng.uniform(0.5, 5, 7)
    res, forces = spatial._score(model, q, tau, 6, local, normals, weights, 0.8, None)  # noqa: SLF001
    res_ref, forces_ref = spatial._score_reference(model, q, tau, 6, local, normals, weights, 0.8)  # noqa: SLF001
    np.testing.assert_allclose(res, res_ref, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(forces, forces_ref, rtol=1e-8, atol=1e-9)


def test_link_kinematics_in_one_pass_equals_pose_and_jacobian():
    model = nominal_model("panda")
    q = np.random.default_rng(8).uniform(-1, 1, (5, 7))
    rot, origin, frame = model.link_kinematics(q, 5)
    r2, o2 = model.link_pose(q, 5)
    np.testing.assert_allclose(rot, r2, atol=1e-14)
    np.testing.assert_allclose(origin, o2, atol=1e-14)
    np.testing.assert_allclose(frame, model.frame_jacobian(q, 5), atol=1e-14)
