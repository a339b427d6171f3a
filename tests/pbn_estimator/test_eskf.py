"""The tip-state filter on known trajectories of the plant (pbn_sim) seen by a noisy 40 Hz tracker:
accuracy against its own covariance, the realised commands against finite differences, the
disturbance f, 5-DOF sensors (roll), NIS consistency."""

from __future__ import annotations

import functools

import numpy as np
from estimator_helpers import AURORA, EVERY, NEEDLE, SETTLE, Run, rms, run, samples, truth

from pbn_estimator import EstimatorConfig, TipStateEstimator, so3
from pbn_estimator.gate import band
from pbn_llc.estimator import CommandEstimator

@functools.lru_cache(maxsize=None)
def aurora_run(seed: int = 1) -> Run:
    return run(EstimatorConfig(), truth(), samples(truth(), *AURORA, seed=seed))


def five_dof_run(spin: float) -> Run:
    """5-DOF samples with an arbitrary roll each, the filter started 0.03 rad off in roll."""
    tr = truth(spin=spin)
    rng = np.random.default_rng(5)
    meas = [(k, p, R @ so3.exp([rng.uniform(-3.0, 3.0), 0.0, 0.0])) for k, p, R in samples(tr, *AURORA, seed=4)]
    meas[0] = (0, meas[0][1], tr.R[0] @ so3.exp([0.03, 0.0, 0.0]))  # the roll prior of reset
    return run(EstimatorConfig(five_dof=True), tr, meas)


def test_pose_errors_stay_within_three_sigma_of_the_filters_own_covariance():
    r = aurora_run()
    assert r.within(3.0) >= 0.95
    assert np.all(rms(r.err_p[SETTLE:]) < 0.3 * AURORA[0])       # ~0.006 mm against 0.05 mm raw
    assert np.all(rms(r.err_theta[SETTLE:]) < 0.3 * AURORA[1])   # ~0.0003 rad against 0.002 rad raw
    assert r.states[-1].counts == (len(truth().t) // EVERY, 0, 0)


def test_realised_commands_are_far_better_than_finite_differences():
    tr, r = truth(), aurora_run()
    filt = rms(r.v_error(tr)[SETTLE:])
    meas = samples(tr, *AURORA, seed=1)
    for tau, factor in ((0.0, 100.0), (0.1, 30.0)):  # raw differences, and low-passed as llc.estimator_tau
        est = CommandEstimator(tau)
        fd = np.array([est.update(tr.t[k], tuple(R.ravel())) for k, _, R in meas]) - tr.v[[k for k, _, _ in meas]]
        assert np.all(filt * factor < rms(fd[SETTLE // EVERY:])), (filt, rms(fd[SETTLE // EVERY:]))
    assert np.all(filt < 3e-4)  # rad/s, against |v| <= Kmax v1 = 0.015


def test_the_disturbance_converges_to_the_truth():
    tr, r = truth(), aurora_run()
    f_end, sd_end = np.array(r.states[-1].f), np.sqrt(np.diag(np.reshape(r.states[-1].f_cov, (2, 2))))
    assert np.all(np.abs(f_end - tr.f[-1]) < 3 * sd_end)
    assert np.all(np.abs(f_end - tr.f[-1]) < 0.25 * np.abs(tr.f[-1]))  # started at 0
    assert np.all(sd_end < 0.2 * EstimatorConfig().p0_f)
    s = r.states[-1]
    v1, (dy, dz) = NEEDLE.v1, tr.delta[-1]
    K = NEEDLE.efm.gain_of_offset(dy, dz)
    assert np.allclose(s.v, ((K + s.f[0]) * dy * v1, (K + s.f[1]) * dz * v1), rtol=1e-12)  # eq. (10)
    J = np.diag([dy * v1, dz * v1])
    assert np.allclose(np.reshape(s.v_cov, (2, 2)), J @ np.reshape(s.f_cov, (2, 2)) @ J, rtol=1e-12)


def test_five_dof_tracks_and_the_roll_stays_within_its_bound():
    r = five_dof_run(spin=0.0)
    assert r.within(3.0) >= 0.95
    assert np.all(rms(r.err_p[SETTLE:]) < 0.3 * AURORA[0])
    assert np.all(rms(r.err_theta[SETTLE:, 1:]) < 0.3 * AURORA[1])  # pitch and yaw measured
    # with one steering plane a roll error looks like a different f: roll is not observable, its
    # error stays near the prior and its sigma never grows beyond it (omega_x = 0)
    assert np.abs(r.err_theta[:, 0]).max() < 0.07
    assert r.sd[:, 3].max() <= EstimatorConfig().p0_roll_rad * (1 + 1e-6)


def test_five_dof_roll_follows_from_the_kinematics_when_the_steering_plane_turns():
    r = five_dof_run(spin=0.1)
    assert r.within(3.0) >= 0.95
    assert r.sd[-1, 3] < 0.3 * EstimatorConfig().p0_roll_rad
    assert abs(r.err_theta[-1, 0]) < 0.01  # from 0.03 rad


def test_a_five_dof_update_ignores_the_samples_roll_and_does_not_move_the_roll():
    cfg = EstimatorConfig(five_dof=True)
    p, R = np.zeros(3), so3.exp([0.1, 0.2, -0.3])
    z = R @ so3.exp([0.0, 0.003, -0.002])
    for t in (0.0, 0.5):
        ends = []
        for roll in (0.0, 1.0, -2.5):  # the roll of the sample is ignored
            est = TipStateEstimator(cfg, NEEDLE)
            est.reset(0.0, p, R.ravel())
            est.predict(t, NEEDLE.v1, (0.5, 0.4))
            R_pred = np.reshape(est.state().R, (3, 3))
            assert est.update(t, p, (z @ so3.exp([roll, 0.0, 0.0])).ravel())
            ends.append(np.reshape(est.state().R, (3, 3)))
        assert np.allclose(ends[0], ends[1], atol=1e-15) and np.allclose(ends[0], ends[2], atol=1e-15)
        turn = so3.log(R_pred.T @ ends[0])
        if t == 0.0:  # H has no roll column: with the roll uncorrelated (at reset) it does not move
            assert abs(turn[0]) < 1e-12 and np.abs(turn[1:]).max() > 1e-3
        else:  # later it moves only through the roll-pitch-yaw correlation the kinematics built
            assert 0 < abs(turn[0]) < np.abs(turn[1:]).max()


def test_with_three_times_the_aurora_noise_the_nis_is_chi_square():
    noise = (3 * AURORA[0], 3 * AURORA[1])
    for five_dof, dof in ((False, 6), (True, 5)):
        cfg = EstimatorConfig(sigma_p_mm=noise[0], sigma_theta_rad=noise[1], five_dof=five_dof)
        log = run(cfg, truth(), samples(truth(), *noise, seed=2)).estimator.log()
        assert log["nis_dof"] == dof and len(log["nis"]) == len(truth().t) // EVERY
        assert log["nis_in_95"] >= 0.90
        assert abs(np.mean(log["nis"]) / dof - 1.0) < 0.1  # E[NIS] = dof
        lo, hi = band(dof)
        assert np.mean([lo <= v <= hi for v in log["nis"]]) == log["nis_in_95"]
