"""The batch's closed loop as one compiled kernel: every tick of every run without Python in between.

:class:`vsis_hil.hq.batch.BatchBench` packs N runs into arrays with a leading run axis and calls
:func:`fly_chunk` once per chunk of ticks (a thousand by default); the kernel loops over the runs
(``prange`` over 2 cores for larger batches) and, inside each run, over the chunk's ticks. A tick
calls the kernels the nodes run, on that run's rows: the crossover pilot
(:func:`vsis_hil.stick.pilot_axis_step`), the control law (:func:`vsis_hil.control.law.law_tick`),
the servo axes (:func:`servo_emulator.first_order.servo_step`) and the plant
(:func:`sim_plant.kernels.plant_full_step`), with the bench's message timing between them (module
docstring of :mod:`vsis_hil.hq.batch`). What cannot be drawn inside the kernel without changing the
random sequences, the plant's sensor noise (one generator for the batch) and the pilot's remnant (one
generator per run), is drawn per chunk in Python in the order the nodes draw it.

Per-run arrays (leading axis N) hold what each node last received (``H``, columns ``H_*``) and the
measures (``ST``, columns ``ST_*``); :data:`STAT_NAMES` names them.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from servo_emulator import model as nl
from servo_emulator.first_order import servo_step
from sim_plant import kernels as pk
from sim_plant.kernels import dryden_step, plant_full_step
from sim_plant.params import SENSOR_NAMES
from vsis_hil.control import law as L
from vsis_hil.stick import pilot_axis_step

__all__ = ["fly_chunk", "STAT_NAMES", "HOLD_NAMES", "RECORDABLE", "C_NAMES", "SOURCES", "signal_code", "is_signal_code"]

#: signals the batch can record, in the record array's order (see :mod:`vsis_hil.hq.batch`)
RECORDABLE = ("t_s", "roc_m_s", "q_rad_s", "p_rad_s", "r_rad_s", "theta_rad", "phi_rad", "beta_rad", "alt_m",
              "tas_m_s", "de_rad", "da_rad", "dr_rad", "de_cmd_rad", "da_cmd_rad", "dr_cmd_rad", "de_req_rad",
              "da_req_rad", "u_req_q_rad", "u_req_p_rad_s", "theta_dot_ref_rad_s", "phi_dot_ref_rad_s",
              "stick_pitch_deg", "stick_roll_deg", "de_saturated", "da_saturated", "dr_saturated", "de_current_a",
              "da_current_a", "de_i_max_a", "da_i_max_a", "engaged")

#: beyond :data:`RECORDABLE`, a signal is a code: one of these sources' base plus its row
#: (``servo_out`` and ``servo_in``: plus 100 per axis as well); :func:`signal_code` builds them
SOURCES = {"plant": 1000, "law_diag": 2000, "law_in": 3000, "servo_out": 4000, "servo_in": 5000, "hold": 6000}


def signal_code(source: str, row: int, axis: int = 0) -> int:
    """The record code of row ``row`` of ``source`` (:data:`SOURCES`): the plant's output vector
    (:mod:`sim_plant.kernels`), the law's diagnostics and inputs (:mod:`vsis_hil.control.law`), a
    servo axis's outputs and inputs (``axis`` 0, 1, 2: elevator, aileron, rudder) or what the nodes
    hold between ticks (:data:`HOLD_NAMES`)."""
    if source not in SOURCES:
        raise ValueError(f"expected a source among {', '.join(SOURCES)}, got {source!r}")
    n_rows = _SOURCE_ROWS[source]
    n_axes = 3 if source.startswith("servo") else 1
    if not 0 <= row < n_rows or not 0 <= axis < n_axes:
        raise ValueError(f"expected a row 0..{n_rows - 1} of {source} and an axis 0..{n_axes - 1}, got {row} "
                         f"and {axis}")
    return SOURCES[source] + 100 * axis + row


def is_signal_code(code) -> bool:
    """Whether ``code`` is one :func:`signal_code` gives (a source's row, an axis only on the servos)."""
    if isinstance(code, bool) or not isinstance(code, (int, np.integer)):
        return False
    base, axis, row = int(code) // 1000 * 1000, int(code) % 1000 // 100, int(code) % 100
    source = next((s for s, b in SOURCES.items() if b == base), None)
    if source is None or row >= _SOURCE_ROWS[source]:
        return False
    return axis < 3 if source.startswith("servo") else axis == 0


#: the measures accumulated per run (in ticks, or rad / deg as their names say)
STAT_NAMES = ("max_e", "max_a", "max_ce", "max_ca", "tot_e", "tot_a", "tot_ce", "tot_ca", "max_r", "tot_r",
              "inside", "stick_s1", "stick_s2", "inc_e", "inc_a", "inc_r", "req_e", "req_a", "stop_q", "stop_p",
              "stick_max_q", "stick_max_p", "beta", "inc_e_up", "inc_e_down", "req_e_up", "req_e_down", "inc_a_up",
              "inc_a_down", "req_a_up", "req_a_down", "inc_r_up", "inc_r_down", "req_r")
(ST_MAX_E, ST_MAX_A, ST_MAX_CE, ST_MAX_CA, ST_TOT_E, ST_TOT_A, ST_TOT_CE, ST_TOT_CA, ST_MAX_R, ST_TOT_R, ST_INSIDE,
 ST_S1, ST_S2, ST_INC_E, ST_INC_A, ST_INC_R, ST_REQ_E, ST_REQ_A, ST_STOP_Q, ST_STOP_P, ST_SMAX_Q, ST_SMAX_P,
 ST_BETA, ST_INC_E_UP, ST_INC_E_DN, ST_REQ_E_UP, ST_REQ_E_DN, ST_INC_A_UP, ST_INC_A_DN, ST_REQ_A_UP,
 ST_REQ_A_DN, ST_INC_R_UP, ST_INC_R_DN, ST_REQ_R) = range(len(STAT_NAMES))

#: what each run's nodes hold between ticks: the messages last received, the run lengths of the flags
HOLD_NAMES = ("roc_seen", "phi_seen", "alt_seen", "he_prev", "ha_prev", "hr_prev", "stick_q_seen", "stick_p_seen",
              "hands_seen", "cmd_de_prev", "cmd_da_prev", "cmd_dr_prev", "surf_de", "surf_da", "surf_dr",
              "sat_dr_prev", "ru_seen", "status_seen", "active_prev", "sat_de_prev", "sat_da_prev", "latched",
              "run_e", "run_a", "run_ce", "run_ca", "run_r", "pilot_started_q", "pilot_started_p",
              "pilot_stepped", "pilot_idx", "pilot_noise_row", "u_req_q_logged", "u_req_p_logged", "latch_tick")
(H_ROC, H_PHI, H_ALT, H_HE, H_HA, H_HR, H_STQ, H_STP, H_HANDS, H_CDE, H_CDA, H_CDR, H_SDE, H_SDA, H_SDR, H_SATDR,
 H_RUSEEN, H_STATUS, H_ACTIVE, H_SATDE, H_SATDA, H_LATCHED, H_RUN_E, H_RUN_A, H_RUN_CE, H_RUN_CA, H_RUN_R,
 H_PST_Q, H_PST_P, H_PSTEPPED, H_PIDX, H_PNROW, H_UREQ_Q_LOG, H_UREQ_P_LOG, H_LATCH_K) = range(len(HOLD_NAMES))

#: the rows of each source of :func:`signal_code`
_SOURCE_ROWS = {"plant": pk.N_OUT, "law_diag": L.N_DIAG, "law_in": L.N_INPUTS, "servo_out": nl.N_OUT,
                "servo_in": nl.N_IN, "hold": len(HOLD_NAMES)}

#: the batch's scalars, one float array (``consts``)
C_NAMES = ("dt", "law_dt", "band_frac", "bank_task", "bank_band_rad", "rudder", "use_pilot", "use_remnant",
           "rem_a", "rem_b", "stick_cycle", "stick_phase", "ru_cycle", "ru_phase", "record_every", "diag_every",
           "q_lo", "q_hi", "p_lo", "p_hi")
(C_DT, C_LAW_DT, C_BAND, C_BANK_TASK, C_BANK_BAND, C_RUDDER, C_USE_PILOT, C_USE_REM, C_REM_A, C_REM_B, C_STICK_CYC,
 C_STICK_PH, C_RU_CYC, C_RU_PH, C_REC_EVERY, C_DIAG_EVERY, C_Q_LO, C_Q_HI, C_P_LO, C_P_HI) = range(len(C_NAMES))

# law inputs the loop sets (the others keep their LawInputs defaults), diagnostics it reads
_X_LP1 = np.array([L.INPUT_NAMES.index(n) for n in ("p_rad_s", "q_rad_s", "r_rad_s", "phi_rad", "theta_rad",
                                                      "tas_m_s", "alpha_rad", "beta_rad", "alt_m", "ny_g")])
_SI = {n: i for i, n in enumerate(SENSOR_NAMES)}
_S_LP1 = np.array([_SI[n] for n in ("p_rad_s", "q_rad_s", "r_rad_s", "phi_rad", "theta_rad", "tas_m_s",
                                    "alpha_rad", "beta_rad", "alt_m", "ny_g")])
_X_LP1 = np.array([L.INPUT_NAMES.index(SENSOR_NAMES[j]) for j in _S_LP1])
_D_UREQ_Q = L.DIAG_NAMES.index("u_req_q_rad")
_D_UREQ_P = L.DIAG_NAMES.index("u_req_p_rad_s")
_D_THDREF = L.DIAG_NAMES.index("theta_dot_ref_rad_s")
_D_PHDREF = L.DIAG_NAMES.index("phi_dot_ref_rad_s")
_D_DE_REQ = L.DIAG_NAMES.index("de_req_rad")
_D_DA_REQ = L.DIAG_NAMES.index("da_req_rad")
_D_DR_REQ = L.DIAG_NAMES.index("dr_req_rad")
_D_ENGAGED = L.D_ENGAGED

# the plant's output rows (measured and true readings, hinge moments) and the readings used below
_O_SENS = pk.O_SENS
_O_TRUTH = pk.O_TRUTH
_O_LOAD = pk.O_LOAD
(_P, _Q, _R, _PD, _QD, _RD, _PHI, _THETA, _TAS, _BETA, _ALT, _ROC) = (
    _SI[n] for n in ("p_rad_s", "q_rad_s", "r_rad_s", "p_dot_rad_s2", "q_dot_rad_s2", "r_dot_rad_s2", "phi_rad",
                     "theta_rad", "tas_m_s", "beta_rad", "alt_m", "roc_m_s"))


@njit(cache=True)
def _clip(v, lo, hi):
    return min(max(v, lo), hi)


@njit(cache=True)
def fly_run(i, k0, k1, consts, task_active, hands, task_cmd, bank_cmd, active_nominal, program, roc_offset,
            prm, nd, lens, pbuf, pst, pnoise, prem, feel,
            lc, ls, lbuf, lhist, lx, lout, ldiag,
            sc, ss, su, so, snl,
            X, U, G, NB, K, SP, SBUF, SSTATE, POUT, PWORK,
            fr_sched, fr_idx, fr_lo, fr_hi, lims, trims, stops,
            sens, H, ST, rec, rec_sig, TURB, TT, TX, W, NBI, WI):
    """Ticks ``k0 .. k1 - 1`` of run ``i``, in place on the run's rows (the arguments of
    :func:`fly_chunk`)."""
    dt = consts[C_DT]
    law_dt = consts[C_LAW_DT]
    rudder = consts[C_RUDDER] != 0.0
    use_pilot = consts[C_USE_PILOT] != 0.0
    use_rem = consts[C_USE_REM] != 0.0
    rem_a = consts[C_REM_A]
    rem_b = consts[C_REM_B]
    stick_cyc = int(consts[C_STICK_CYC])
    stick_ph = int(consts[C_STICK_PH])
    ru_cyc = int(consts[C_RU_CYC])
    ru_ph = int(consts[C_RU_PH])
    rec_every = int(consts[C_REC_EVERY])
    diag_every = int(consts[C_DIAG_EVERY])
    n_axes = 3 if rudder else 2
    h = H[i]
    st = ST[i]
    x = lx[i]
    sn = sens[i]
    po = POUT[i]
    tde, tda, tdr = trims[i, 0], trims[i, 1], trims[i, 2]
    for k in range(k0, k1):
        # -- stick node: what the pilot sees, the stick this tick
        if use_pilot:
            if task_active[k] and hands[k]:
                cmd_roc = task_cmd[k] + roc_offset[i]
                cmd_phi = bank_cmd[k]
                idx = int(h[H_PIDX])
                row = int(h[H_PNROW])
                f_q = 0.0
                f_p = 0.0
                for ax in range(2):
                    Lx = lens[ax]
                    w = idx % Lx
                    first = h[H_PST_Q + ax] == 0.0
                    h[H_PST_Q + ax] = 1.0
                    if ax == 0:
                        f_q = pilot_axis_step(0, i, first, cmd_roc - h[H_ROC], cmd_roc, prm, nd, Lx, w, pbuf, pst,
                                              pnoise[row, 0, i], use_rem, prem, rem_a, rem_b)
                    else:
                        f_p = pilot_axis_step(1, i, first, cmd_phi - h[H_PHI], cmd_phi, prm, nd, Lx, w, pbuf, pst,
                                              pnoise[row, 1, i], use_rem, prem, rem_a, rem_b)
                h[H_PIDX] = idx + 1
                h[H_PNROW] = row + 1
                h[H_PSTEPPED] = 1.0
                stick_q = _clip(f_q / feel[0, 0, i], -feel[0, 1, i], feel[0, 1, i])
                stick_p = _clip(f_p / feel[1, 0, i], -feel[1, 1, i], feel[1, 1, i])
            else:
                if h[H_PSTEPPED] != 0.0:   # forget what was seen; the remnant runs on
                    pbuf[:, :, i] = 0.0
                    pst[:, :, i] = 0.0
                    h[H_PST_Q] = 0.0
                    h[H_PST_P] = 0.0
                    h[H_PSTEPPED] = 0.0
                stick_q = 0.0
                stick_p = 0.0
        else:
            stick_q = program[k, i, 0]
            stick_p = program[k, i, 1]
        # -- controller node
        for c in range(10):
            x[_X_LP1[c]] = sn[_S_LP1[c]]
        x[L.X_P_DOT] = sn[_PD]
        x[L.X_Q_DOT] = sn[_QD]
        x[L.X_R_DOT] = sn[_RD]
        x[L.X_DA] = h[H_SDA]
        x[L.X_DE] = h[H_SDE]
        x[L.X_DR] = h[H_SDR]
        x[L.X_STICK_PITCH] = h[H_STQ]
        x[L.X_STICK_ROLL] = h[H_STP]
        x[L.X_HANDS_ON] = h[H_HANDS]
        status = h[H_STATUS] != 0.0
        x[L.X_SERVO_ACTIVE] = h[H_ACTIVE] if status else 0.0
        x[L.X_SAT_DE] = h[H_SATDE] if status else 0.0
        x[L.X_SAT_DA] = h[H_SATDA] if status else 0.0
        x[L.X_SAT_DR] = h[H_SATDR] if h[H_RUSEEN] != 0.0 else 0.0
        L.law_tick(lc[i], ls[i], lbuf[i], lhist[i], x, law_dt, lout[i], ldiag[i])
        d = ldiag[i]
        cde = _clip(lout[i, L.O_DE], lims[0, 0], lims[0, 1])
        cda = _clip(lout[i, L.O_DA], lims[1, 0], lims[1, 1])
        cdr = _clip(lout[i, L.O_DR], lims[2, 0], lims[2, 1])
        # -- servo node: last tick's command, loads and altitude; clutch from the interlock
        fault = False
        for a in range(n_axes):
            u = su[a, i]
            u[nl.I_CMD] = h[H_CDE + a]
            u[nl.I_H] = h[H_HE + a]
            u[nl.I_ALT] = h[H_ALT]
            u[nl.I_ENGAGED] = h[H_ACTIVE]
            u[nl.I_MECH] = trims[i, a]
            u[nl.I_FORCE] = 0.0
            u[nl.I_GRAD] = np.nan
            u[nl.I_FAULT] = 0.0
            servo_step(sc[a, i], ss[a, i], u, so[a, i], snl[a, i])
            if so[a, i, nl.O_FAULT] != 0.0:
                fault = True
        if fault:
            if h[H_LATCHED] == 0.0:
                h[H_LATCH_K] = k  # the tick the servos latched out (the interlock's SERVO_FAULT)
            h[H_LATCHED] = 1.0
        active = active_nominal[k] and h[H_LATCHED] == 0.0
        # -- plant node: last tick's surfaces
        U[i, 0] = h[H_SDE]
        U[i, 1] = h[H_SDA]
        U[i, 2] = h[H_SDR]
        if TURB[i]:  # this tick's gust, then the filters advance (the plant node's order)
            dryden_step(TX[i], TT[i], W[k - k0, WI[i]], G[i])
        plant_full_step(X[i], U[i], G[i], NB[k - k0, NBI[i]], K[i], SP, SBUF[i], SSTATE[i], dt, po, PWORK[i])
        # -- measures of this tick
        sat_e = so[0, i, nl.O_SAT] != 0.0
        sat_a = so[1, i, nl.O_SAT] != 0.0
        # the combined flag as the bench measures it (vsis_hil.bench.metrics.frame_servo_measures):
        # the measured rate this tick's SensorRates frame carries, and the pilot's request u_req as
        # the controller's diagnostics last logged it (every diag_every ticks, in the period's middle)
        if k % diag_every == diag_every // 2:
            h[H_UREQ_Q_LOG] = d[_D_UREQ_Q]
            h[H_UREQ_P_LOG] = d[_D_UREQ_P]
        q_meas = _clip(po[_O_SENS + _Q], consts[C_Q_LO], consts[C_Q_HI])
        p_meas = _clip(po[_O_SENS + _P], consts[C_P_LO], consts[C_P_HI])
        comb_e = sat_e and h[H_UREQ_Q_LOG] * q_meas < 0
        comb_a = sat_a and h[H_UREQ_P_LOG] * p_meas < 0
        flags = (sat_e, sat_a, comb_e, comb_a)
        for f in range(4):
            fl = 1.0 if flags[f] else 0.0
            r = (h[H_RUN_E + f] + fl) * fl
            h[H_RUN_E + f] = r
            st[ST_MAX_E + f] = max(st[ST_MAX_E + f], r)
            st[ST_TOT_E + f] += fl
        if rudder:
            fl = 1.0 if so[2, i, nl.O_SAT] != 0.0 else 0.0
            r = (h[H_RUN_R] + fl) * fl
            h[H_RUN_R] = r
            st[ST_MAX_R] = max(st[ST_MAX_R], r)
            st[ST_TOT_R] += fl
        sq = h[H_STQ]
        sp_ = h[H_STP]
        if task_active[k]:
            if consts[C_BANK_TASK] != 0.0:
                if abs(po[_O_TRUTH + _PHI] - bank_cmd[k]) <= consts[C_BANK_BAND]:
                    st[ST_INSIDE] += 1.0
            else:
                cr = task_cmd[k]
                if abs(po[_O_TRUTH + _ROC] - cr) <= consts[C_BAND] * abs(cr):
                    st[ST_INSIDE] += 1.0
            st[ST_S1] += sq
            st[ST_S2] += sq * sq
            aq = abs(sq)
            ap = abs(sp_)
            if aq >= stops[i, 0]:
                st[ST_STOP_Q] += 1.0
            if ap >= stops[i, 1]:
                st[ST_STOP_P] += 1.0
            st[ST_SMAX_Q] = max(st[ST_SMAX_Q], aq)
            st[ST_SMAX_P] = max(st[ST_SMAX_P], ap)
        if d[_D_ENGAGED] != 0.0:
            # the largest increments from trim, and per direction (the servo's band is off-centre
            # when it holds a trim offset: the request is compared with what was achieved the same way)
            ie = h[H_SDE] - tde
            ia = h[H_SDA] - tda
            re_ = d[_D_DE_REQ] - tde
            ra = d[_D_DA_REQ] - tda
            st[ST_INC_E] = max(st[ST_INC_E], abs(ie))
            st[ST_INC_A] = max(st[ST_INC_A], abs(ia))
            st[ST_REQ_E] = max(st[ST_REQ_E], abs(re_))
            st[ST_REQ_A] = max(st[ST_REQ_A], abs(ra))
            ir = h[H_SDR] - tdr
            st[ST_INC_R] = max(st[ST_INC_R], abs(ir))
            st[ST_INC_R_UP] = max(st[ST_INC_R_UP], ir)
            st[ST_INC_R_DN] = min(st[ST_INC_R_DN], ir)
            st[ST_REQ_R] = max(st[ST_REQ_R], abs(d[_D_DR_REQ] - tdr))
            st[ST_INC_E_UP] = max(st[ST_INC_E_UP], ie)
            st[ST_INC_E_DN] = min(st[ST_INC_E_DN], ie)
            st[ST_REQ_E_UP] = max(st[ST_REQ_E_UP], re_)
            st[ST_REQ_E_DN] = min(st[ST_REQ_E_DN], re_)
            st[ST_INC_A_UP] = max(st[ST_INC_A_UP], ia)
            st[ST_INC_A_DN] = min(st[ST_INC_A_DN], ia)
            st[ST_REQ_A_UP] = max(st[ST_REQ_A_UP], ra)
            st[ST_REQ_A_DN] = min(st[ST_REQ_A_DN], ra)
        st[ST_BETA] = max(st[ST_BETA], abs(po[_O_TRUTH + _BETA]))
        if rec_sig.shape[0] > 0 and k % rec_every == rec_every // 2:
            j = (k - rec_every // 2) // rec_every
            for m in range(rec_sig.shape[0]):
                rec[j, m, i] = _signal(rec_sig[m], k * dt, po, h, cde, cda, cdr, d, so, su, x, i, rudder)
        # -- advance: every message sent this tick becomes visible
        for f in range(fr_sched.shape[0]):
            if k % fr_sched[f, 0] == fr_sched[f, 1]:
                for c in range(fr_idx.shape[1]):
                    s_i = fr_idx[f, c]
                    sn[s_i] = _clip(po[_O_SENS + s_i], fr_lo[f, c], fr_hi[f, c])
        h[H_ROC] = sn[_ROC]
        h[H_PHI] = sn[_PHI]
        h[H_ALT] = sn[_ALT]
        for a in range(3):
            h[H_HE + a] = _clip(po[_O_LOAD + a], lims[3 + a, 0], lims[3 + a, 1])
        if k % stick_cyc == stick_ph:
            h[H_STQ] = stick_q
            h[H_STP] = stick_p
            h[H_HANDS] = 1.0 if hands[k] else 0.0
        h[H_CDE] = cde
        h[H_CDA] = cda
        h[H_CDR] = cdr
        h[H_SDE] = _clip(so[0, i, nl.O_SURFACE], lims[6, 0], lims[6, 1])
        h[H_SDA] = _clip(so[1, i, nl.O_SURFACE], lims[7, 0], lims[7, 1])
        if rudder and k % ru_cyc == ru_ph:
            h[H_SDR] = _clip(so[2, i, nl.O_SURFACE], lims[8, 0], lims[8, 1])
            h[H_SATDR] = 1.0 if so[2, i, nl.O_SAT] != 0.0 else 0.0
            h[H_RUSEEN] = 1.0
        h[H_STATUS] = 1.0
        h[H_ACTIVE] = 1.0 if active else 0.0
        h[H_SATDE] = 1.0 if sat_e else 0.0
        h[H_SATDA] = 1.0 if sat_a else 0.0


@njit(cache=True)
def _signal(sig, t, po, h, cde, cda, cdr, d, so, su, x, i, rudder):
    """Recordable signal ``sig`` (index into :data:`RECORDABLE`, or a :func:`signal_code`) of run
    ``i`` at this tick."""
    if sig >= 1000:
        base = sig // 1000
        axis = (sig % 1000) // 100
        row = sig % 100
        if base == 1:
            return po[row]
        if base == 2:
            return d[row]
        if base == 3:
            return x[row]
        if base == 4:
            return so[axis, i, row] if axis < so.shape[0] else np.nan
        if base == 5:
            return su[axis, i, row] if axis < su.shape[0] else np.nan
        return h[row]
    if sig == 0:
        return t
    if sig <= 9:
        row = (0, _ROC, _Q, _P, _R, _THETA, _PHI, _BETA, _ALT, _TAS)[sig]
        return po[_O_TRUTH + row]
    if sig == 10:
        return h[H_SDE]
    if sig == 11:
        return h[H_SDA]
    if sig == 12:
        return h[H_SDR]
    if sig == 13:
        return cde
    if sig == 14:
        return cda
    if sig == 15:
        return cdr
    if sig <= 21:
        return d[(0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, _D_DE_REQ, _D_DA_REQ, _D_UREQ_Q, _D_UREQ_P,
                  _D_THDREF, _D_PHDREF)[sig]]
    if sig == 22:
        return h[H_STQ]
    if sig == 23:
        return h[H_STP]
    if sig == 24:
        return 1.0 if so[0, i, nl.O_SAT] != 0.0 else 0.0
    if sig == 25:
        return 1.0 if so[1, i, nl.O_SAT] != 0.0 else 0.0
    if sig == 26:
        return 1.0 if rudder and so[2, i, nl.O_SAT] != 0.0 else 0.0
    if sig == 27:
        return so[0, i, nl.O_CURRENT]
    if sig == 28:
        return so[1, i, nl.O_CURRENT]
    if sig == 29:
        return so[0, i, nl.O_I_MAX]
    if sig == 30:
        return so[1, i, nl.O_I_MAX]
    return 1.0 if d[_D_ENGAGED] != 0.0 else 0.0


@njit(cache=True, parallel=True)
def fly_chunk(k0, k1, consts, task_active, hands, task_cmd, bank_cmd, active_nominal, program, roc_offset,
              prm, nd, lens, pbuf, pst, pnoise, prem, feel,
              lc, ls, lbuf, lhist, lx, lout, ldiag,
              sc, ss, su, so, snl,
              X, U, G, NB, K, SP, SBUF, SSTATE, POUT, PWORK,
              fr_sched, fr_idx, fr_lo, fr_hi, lims, trims, stops,
              sens, H, ST, rec, rec_sig, TURB, TT, TX, W, NBI, WI):
    """Ticks ``k0 .. k1 - 1`` of every run, the runs in parallel (:func:`fly_run`); one parallel
    launch a chunk, so even a batch of one run pays it only once per thousand ticks."""
    for i in prange(X.shape[0]):
        fly_run(i, k0, k1, consts, task_active, hands, task_cmd, bank_cmd, active_nominal, program, roc_offset,
                prm, nd, lens, pbuf, pst, pnoise, prem, feel, lc, ls, lbuf, lhist, lx, lout, ldiag,
                sc, ss, su, so, snl, X, U, G, NB, K, SP, SBUF, SSTATE, POUT, PWORK,
                fr_sched, fr_idx, fr_lo, fr_hi, lims, trims, stops, sens, H, ST, rec, rec_sig, TURB, TT, TX, W, NBI, WI)
