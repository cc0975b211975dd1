/* steerguard: the RTI step's frame (u_{-1}, shift, fallback, final clip) and the safety
 * monitor. Mirrors steerguard.control.fallback (MoveGuard, WarmPlan, guard_moves),
 * steerguard.control.mpc.TorqueMPC.step and steerguard.control.guard.SafetyMonitor: a
 * change of their rules must be made here too (the tests compare both, step by step). */
#include <math.h>
#include <string.h>

#include "sg_controller.h"
#ifndef SG_MONITOR_ONLY
#include "sg_rti_step.h"
#endif

static double sg_clip(double x, double lo, double hi) {
  /* min(max(x, lo), hi), as the Python code: NaN-free arguments only */
  double y = x < lo ? lo : x;
  return y > hi ? hi : y;
}

#ifndef SG_MONITOR_ONLY
/* Final guard: each move within the rate limit of the one before (13d), then within the
 * torque limits (13c); NaN becomes the previous move. */
static void sg_guard_moves(double* moves, double u_prev) {
  double prev = u_prev;
  for (int k = 0; k < SG_M; ++k) {
    double u = isfinite(moves[k]) ? moves[k] : prev;
    u = sg_clip(u, prev + SG_DTAU_MIN * SG_TS, prev + SG_DTAU_MAX * SG_TS); /* (13d) */
    u = sg_clip(u, SG_TAU_MIN, SG_TAU_MAX);                                 /* (13c) */
    moves[k] = prev = u;
  }
}

static void sg_plan_clear(sg_ctrl_t* c) {
  for (int i = 0; i <= SG_N; ++i) c->w[i] = 0.0;
  c->remaining = 0;
}

/* Drop the first SG_M inputs of the plan, repeat the last one; keep the slack. */
static void sg_plan_shift(double* w) {
  double last = w[SG_N - 1];
  for (int i = 0; i < SG_N - SG_M; ++i) w[i] = w[i + SG_M];
  for (int i = SG_N - SG_M; i < SG_N; ++i) w[i] = last;
}

void sg_ctrl_reset(sg_ctrl_t* c) {
  sg_plan_clear(c);
  c->last_move = 0.0;
  c->status = SG_INACTIVE;
  c->cost = NAN;
}

static int sg_finish(sg_ctrl_t* c, double* moves, double u_prev, int status) {
  sg_guard_moves(moves, u_prev); /* whatever came before, the limits hold */
  c->last_move = moves[SG_M - 1];
  c->status = status;
  return status;
}

static int sg_ramp(sg_ctrl_t* c, double* moves, double u_prev, int status) {
  for (int k = 0; k < SG_M; ++k) moves[k] = 0.0;
  return sg_finish(c, moves, u_prev, status);
}

int sg_ctrl_step(sg_ctrl_t* c, int active, const double* zeta0, double tau_applied,
                 const double* kappa, const double* ey_min, const double* ey_max,
                 double* moves) {
  double u_prev = isfinite(tau_applied) ? tau_applied : c->last_move; /* (13f) */
  if (!active) { /* zero torque first: switched off -> let go, within the rate limit */
    sg_plan_clear(c);
    return sg_ramp(c, moves, u_prev, SG_INACTIVE);
  }
  /* p = [zeta_0, u_{-1}, kappa, ey_min, ey_max, J_eq, b_eq, k_eq, w_0..w_{N-1}] */
  double p[SG_NP];
  int j = 0;
  for (int i = 0; i < SG_NX; ++i) p[j++] = zeta0[i];
  p[j++] = u_prev;
  for (int i = 0; i < SG_N; ++i) p[j++] = kappa[i];
  for (int i = 0; i < SG_N; ++i) p[j++] = ey_min[i];
  for (int i = 0; i < SG_N; ++i) p[j++] = ey_max[i];
  p[j++] = SG_J_EQ;
  p[j++] = SG_B_EQ;
  p[j++] = SG_K_EQ;
  for (int i = 0; i < SG_N; ++i) p[j++] = 0.0; /* the paper's prediction: no driver torque */

  double out[SG_NOUT];
  const double* arg[SG_SZ_ARG];
  double* res[SG_SZ_RES];
  memset(arg, 0, sizeof arg);
  memset(res, 0, sizeof res);
  arg[0] = c->w;
  arg[1] = p;
  res[0] = out;
  /* A non-finite parameter fails the solve before it starts: a QP solver may return
   * finite garbage for NaN data. */
  int ok = 1;
  for (int i = 0; ok && i < SG_NP; ++i) ok = isfinite(p[i]);
  if (ok) {
    int mem = sg_rti_step_checkout();
    ok = sg_rti_step(arg, res, (casadi_int*)c->iw, c->rw, mem) == 0;
    sg_rti_step_release(mem);
  }
  for (int i = 0; ok && i <= SG_N; ++i) ok = isfinite(out[i]);
  if (ok) {
    memcpy(c->w, out, sizeof(double) * (SG_N + 1));
    c->remaining = SG_N;
    c->cost = out[SG_N + 1];
    for (int k = 0; k < SG_M; ++k) moves[k] = out[k];
    return sg_finish(c, moves, u_prev, SG_OK);
  }
  c->cost = NAN;
  /* Fallback: the previous plan shifted by the moves applied since, while it lasts. */
  c->remaining -= SG_M;
  if (c->remaining >= SG_M) {
    sg_plan_shift(c->w);
    for (int k = 0; k < SG_M; ++k) moves[k] = c->w[k];
    return sg_finish(c, moves, u_prev, SG_FALLBACK_SHIFT);
  }
  sg_plan_clear(c);
  return sg_ramp(c, moves, u_prev, SG_FALLBACK_RAMP);
}

#endif /* SG_MONITOR_ONLY */

/* ---- safety monitor ------------------------------------------------------------------ */

void sg_monitor_reset(sg_monitor_t* m) {
  m->started = 0;
  m->t = 0.0;
  m->out = 0.0;
  m->hist_start = m->hist_len = 0;
  m->overridden = 0;
  m->quiet = 0;
  m->quiet_since = 0.0;
  m->effort = 0.0;
  m->steps = m->abs_clips = m->rate_limited = m->window_limited = 0;
  m->bad_inputs = m->clock_faults = m->overrides = 0;
  m->override_s = 0.0;
}

/* Latch the override when the driver opposes beyond the allowance; release it once |tau_d|
 * has stayed below the release torque for the release time. */
#define SG_NO_TORQUE 1e-6 /* [Nm]: commands below it have no direction */

static void sg_update_override(sg_monitor_t* m, double t, double elapsed, double prev,
                               double req, double tau_d) {
  if (m->overridden) {
    m->override_s += elapsed;
    if (fabs(tau_d) < SG_MON_RELEASE_TORQUE) { /* false for NaN: a dead sensor never releases */
      if (!m->quiet) {
        m->quiet = 1;
        m->quiet_since = t;
      }
      if (t - m->quiet_since >= SG_MON_RELEASE_TIME) m->overridden = 0;
    } else {
      m->quiet = 0;
    }
    return;
  }
  /* The assistance opposes the driver if what is applied does, or what is about to be
   * (guard.py _update_override); a command below SG_NO_TORQUE has no direction. */
  double r = isfinite(req) ? req : 0.0;
  int opposes = (fabs(prev) > SG_NO_TORQUE && prev * tau_d < 0.0)
                || (fabs(r) > SG_NO_TORQUE && r * tau_d < 0.0);
  int latch;
  if (SG_MON_OVERRIDE_RULE > 0.5) {
    /* torque-time: a one-sided CUSUM of the opposing torque's excess over the allowance
     * (guard.py): a reflex of the arms drains away, a held effort latches. */
    double opp = (opposes && isfinite(tau_d)) ? fabs(tau_d) : 0.0;
    double e = m->effort + (opp - SG_MON_OVERRIDE_TORQUE)
                               * (elapsed < SG_MON_DT_MAX ? elapsed : SG_MON_DT_MAX);
    m->effort = e > 0.0 ? e : 0.0;
    latch = m->effort >= SG_MON_OVERRIDE_IMPULSE || opp >= SG_MON_OVERRIDE_PEAK;
  } else {
    latch = opposes && fabs(tau_d) > SG_MON_OVERRIDE_TORQUE; /* level: panda's rule */
  }
  if (latch) {
    m->overridden = 1;
    m->quiet = 0;
    m->effort = 0.0;
    m->overrides++;
  }
}

double sg_monitor_filter(sg_monitor_t* m, double t, double req, double tau_d, double vx,
                         int active, int* reason) {
  int r_dummy;
  if (reason == 0) reason = &r_dummy;
  double prev = m->out;
  m->steps++;
  if (!isfinite(t) || (m->started && t <= m->t)) { /* no elapsed time: hold */
    m->clock_faults++;
    *reason = SG_MON_CLOCK;
    return prev;
  }
  /* Real-time window: forget outputs older than the window. */
  while (m->hist_len > 0 && m->hist_t[m->hist_start] < t - SG_MON_WINDOW) {
    m->hist_start = (m->hist_start + 1) % SG_MON_HIST;
    m->hist_len--;
  }
  if (m->hist_len == SG_MON_HIST) { /* more steps in one window than kept: hold */
    *reason = SG_MON_CLOCK;
    return prev;
  }
  double elapsed = m->started ? t - m->t : 0.0; /* first call: start from 0 Nm */
  double dt = elapsed < SG_MON_DT_MAX ? elapsed : SG_MON_DT_MAX;
  sg_update_override(m, t, elapsed, prev, req, tau_d);

  int r = -1; /* "not allowed -> zero" first */
  if (!isfinite(req)) r = SG_MON_BAD_REQUEST;
  else if (!(isfinite(tau_d) && isfinite(vx))) r = SG_MON_BAD_SENSOR;
  else if (!active) r = SG_MON_INACTIVE;
  else if (vx < SG_MON_V_MIN) r = SG_MON_LOW_SPEED;
  else if (m->overridden) r = SG_MON_OVERRIDE;
  if (r == SG_MON_BAD_REQUEST || r == SG_MON_BAD_SENSOR) m->bad_inputs++;
  int abs_clip = r < 0 && fabs(req) > SG_MON_TAU_MAX;
  double target = r >= 0 ? 0.0 : sg_clip(req, -SG_MON_TAU_MAX, SG_MON_TAU_MAX);

  /* Per-step rate limit on the magnitude: toward zero at rate_down, past zero (and away
   * from it) at rate_up. */
  double mag = fabs(prev);
  double sgn = prev >= 0.0 ? 1.0 : -1.0;
  double toward = mag - SG_MON_RATE_DOWN * dt;
  if (toward < 0.0) {
    double rest = dt - mag / SG_MON_RATE_DOWN;
    toward = -SG_MON_RATE_UP * (rest > 0.0 ? rest : 0.0);
  }
  double lo = sgn * toward, hi = sgn * (mag + SG_MON_RATE_UP * dt);
  if (sgn < 0.0) {
    double tmp = lo;
    lo = hi;
    hi = tmp;
  }
  double out_rate = sg_clip(target, lo, hi);

  double out = out_rate;
  if (m->hist_len > 0) {
    double vmin = INFINITY, vmax = -INFINITY;
    for (int i = 0; i < m->hist_len; ++i) {
      double v = m->hist_v[(m->hist_start + i) % SG_MON_HIST];
      if (v < vmin) vmin = v;
      if (v > vmax) vmax = v;
    }
    /* Away from zero only (panda's rt check): zero is always inside, so a fade is never
     * slowed (guard.py, guarantee 3). */
    double w_hi = (vmin > 0.0 ? vmin : 0.0) + SG_MON_WINDOW_DELTA;
    double w_lo = (vmax < 0.0 ? vmax : 0.0) - SG_MON_WINDOW_DELTA;
    out = sg_clip(out_rate, w_lo, w_hi);
  }
  out = sg_clip(out, -SG_MON_TAU_MAX, SG_MON_TAU_MAX); /* the last line of defence */
  m->abs_clips += abs_clip;
  m->rate_limited += out_rate != target;
  m->window_limited += out != out_rate;

  if (r < 0) {
    if (out != out_rate) r = SG_MON_WINDOW_LIMIT;
    else if (out_rate != target) r = SG_MON_RATE_LIMIT;
    else if (abs_clip) r = SG_MON_ABS_LIMIT;
    else r = SG_MON_OK;
  }
  *reason = r;
  m->started = 1;
  m->t = t;
  m->out = out;
  int end = (m->hist_start + m->hist_len) % SG_MON_HIST;
  m->hist_t[end] = t;
  m->hist_v[end] = out;
  m->hist_len++;
  return out;
}

/* ---- sizes, for a caller that allocates the records itself (e.g. through ctypes) ---- */

#ifndef SG_MONITOR_ONLY
unsigned long sg_ctrl_sizeof(void) { return (unsigned long)sizeof(sg_ctrl_t); }
#endif

unsigned long sg_monitor_sizeof(void) { return (unsigned long)sizeof(sg_monitor_t); }

#ifndef SG_MONITOR_ONLY
void sg_dims(int* n, int* m, int* nx) {
  *n = SG_N;
  *m = SG_M;
  *nx = SG_NX;
}
#endif
