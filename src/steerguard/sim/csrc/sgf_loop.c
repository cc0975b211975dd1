/* steerguard: the simulator's fine steps over one hold interval, compiled.
 *
 * Mirrors, operation for operation, steerguard.sim.world.World.advance for what
 * steerguard.sim.fast.unsupported() accepts: the EPS (the safety monitor of
 * control/csrc/sg_controller.c, then the motor gain), the paper's driver (sim/driver.py,
 * Driver.intent without perception delay, co-contraction or resistance), the plant's RK4
 * step (CasADi-generated from sim/plant.py, sgf_plant) and the IDM traffic (sim/traffic.py,
 * models/idm.py). A change of their rules must be made here too (tests/test_fast.py
 * compares both paths array by array).
 *
 * Units: torques [Nm], angles [rad], lengths [m], speeds [m/s], time [s].
 * sg_config.h (written by steerguard.sim.fast) defines the monitor's limits (SG_MON_*),
 * the parameter indices SGF_P_* and SGF_NP, and the work sizes of sgf_plant. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "sg_config.h"

#define SG_MONITOR_ONLY
#include "sg_controller.c"

#define SGF_NX 8
/* steerguard.state.X */
enum { X_VX = 0, X_VY, X_R, X_EPSI, X_EY, X_S, X_THETA, X_THETA_DOT };

int sgf_plant(const double** arg, double** res, long long int* iw, double* w, int mem);

typedef struct {
  double P[SGF_NP];
  int n;             /* TVs */
  int* lane;         /* [n] lane of each TV [-] */
  unsigned char* reacts;
  double *v_des, *s0, *v0, *s, *v, *gap, *vl, *acc; /* [n] */
  double x0[SGF_NX], x[SGF_NX];
  double tau_d_meas, tau_last;
  /* driver */
  double t_felt, t_yield, blend_from, last, perceived[2];
  int has_felt, has_yield, has_blend, has_last, has_seen, target_lane;
  sg_monitor_t mon;
  double in[SGF_NX + 8], out[SGF_NX + 2];
  long long int iw[SGF_SZ_IW];
  double w[SGF_SZ_W];
} sgf_t;

static int sgf_lane_of(double lane_width, double ey) { /* road.lane_of */
  return (int)floor(ey / lane_width + 0.5);
}

void sgf_reset(sgf_t* f) {
  memcpy(f->x, f->x0, sizeof f->x);
  for (int i = 0; i < f->n; ++i) {
    f->s[i] = f->s0[i];
    f->v[i] = f->v0[i];
  }
  f->tau_d_meas = f->tau_last = 0.0;
  f->has_felt = f->has_yield = f->has_last = f->has_seen = 0;
  f->t_felt = f->t_yield = f->last = 0.0;
  f->target_lane = 0;
  /* Driver.reset: blend_from None during a lane change, else -inf */
  f->has_blend = f->P[SGF_P_LANE_CHANGE] == 0.0;
  f->blend_from = -INFINITY;
  f->perceived[0] = f->perceived[1] = 0.0;
  sg_monitor_reset(&f->mon);
}

sgf_t* sgf_new(const double* P, int n, const int* lane, const unsigned char* reacts,
               const double* v_des, const double* s0, const double* v0, const double* x0) {
  sgf_t* f = calloc(1, sizeof(sgf_t));
  if (f == 0) return 0;
  memcpy(f->P, P, sizeof f->P);
  memcpy(f->x0, x0, sizeof f->x0);
  f->n = n;
  int m = n > 0 ? n : 1;
  f->lane = calloc(m, sizeof(int));
  f->reacts = calloc(m, 1);
  double* d = calloc(8 * (size_t)m, sizeof(double));
  if (f->lane == 0 || f->reacts == 0 || d == 0) {
    free(f->lane);
    free(f->reacts);
    free(d);
    free(f);
    return 0;
  }
  f->v_des = d, f->s0 = d + m, f->v0 = d + 2 * m, f->s = d + 3 * m, f->v = d + 4 * m;
  f->gap = d + 5 * m, f->vl = d + 6 * m, f->acc = d + 7 * m;
  for (int i = 0; i < n; ++i) {
    f->lane[i] = lane[i];
    f->reacts[i] = reacts[i];
    f->v_des[i] = v_des[i];
    f->s0[i] = s0[i];
    f->v0[i] = v0[i];
  }
  sgf_reset(f);
  return f;
}

void sgf_free(sgf_t* f) {
  if (f == 0) return;
  free(f->lane);
  free(f->reacts);
  free(f->v_des);
  free(f);
}

static double sgf_dead_band(double v, double width) { /* driver._dead_band */
  if (!(width > 0.0)) return v;
  double a = fabs(v) - width;
  return copysign(a > 0.0 ? a : 0.0, v);
}

static double sgf_lane_keeping(const sgf_t* f, int lane) { /* _lane_keeping_perceived */
  const double* P = f->P;
  double e = sgf_dead_band(f->perceived[0] - lane * P[SGF_P_LANE_WIDTH], P[SGF_P_THR_EY]);
  double e_dot = sgf_dead_band(f->perceived[1], P[SGF_P_THR_RATE]);
  return P[SGF_P_THETA_FF] - P[SGF_P_G] * (P[SGF_P_W2] * e + P[SGF_P_ZW2] * e_dot);
}

static double sgf_sine(const sgf_t* f, double t) { /* Driver.sine */
  const double* P = f->P;
  double tau = t - P[SGF_P_START];
  if (P[SGF_P_LANE_CHANGE] == 0.0 || tau < 0.0 || tau > P[SGF_P_DURATION]) return 0.0;
  return P[SGF_P_SIGN] * P[SGF_P_AMPLITUDE]
         * sin(2.0 * 3.141592653589793 * tau / P[SGF_P_DURATION]);
}

/* Driver.intent: the intended wheel angle [rad] and its rate [rad/s] for the step from t. */
static void sgf_intent(sgf_t* f, double t, const double* x, double tau_c, double dt,
                       double* th_d_out, double* rate_out) {
  const double* P = f->P;
  /* _perceive without delay: the lag on [e_y, e_y'] (1e) */
  double now0 = x[X_EY], now1 = x[X_VX] * sin(x[X_EPSI]) + x[X_VY] * cos(x[X_EPSI]);
  if (!f->has_seen) {
    f->has_seen = 1;
    f->perceived[0] = now0;
    f->perceived[1] = now1;
  }
  double a = P[SGF_P_LAG_A];
  f->perceived[0] = f->perceived[0] + a * (now0 - f->perceived[0]);
  f->perceived[1] = f->perceived[1] + a * (now1 - f->perceived[1]);
  if (P[SGF_P_LANE_CHANGE] != 0.0 && !f->has_blend) {
    double end = P[SGF_P_START] + P[SGF_P_DURATION];
    if (P[SGF_P_YIELDS] != 0.0 && t >= P[SGF_P_START]) {
      if (!f->has_felt && fabs(tau_c) > P[SGF_P_THRESHOLD]) {
        f->has_felt = 1;
        f->t_felt = t;
      }
      if (f->has_felt && t >= f->t_felt + P[SGF_P_REACTION_TIME]) {
        f->has_yield = 1;
        f->t_yield = t;
        f->target_lane = sgf_lane_of(P[SGF_P_LANE_WIDTH], x[X_EY]);
        f->has_blend = 1;
        f->blend_from = t;
      }
    }
    if (!f->has_blend && t >= end) {
      f->target_lane = (int)P[SGF_P_SIGN];
      f->has_blend = 1;
      f->blend_from = end;
    }
  }
  double th_d;
  if (!f->has_blend) {
    th_d = P[SGF_P_THETA_FF] + sgf_sine(f, t);
    if (t < P[SGF_P_START]) th_d = sgf_lane_keeping(f, 0);
  } else {
    double bt = P[SGF_P_BLEND_TIME];
    double w = 1.0;
    if (!(bt <= 0.0)) {
      double r = (t - f->blend_from) / bt;
      w = r < 1.0 ? r : 1.0; /* min(1.0, r) */
    }
    double th_lk = sgf_lane_keeping(f, f->target_lane);
    th_d = w >= 1.0 ? th_lk : w * th_lk + (1 - w) * (P[SGF_P_THETA_FF] + sgf_sine(f, t));
  }
  *rate_out = f->has_last ? (th_d - f->last) / dt : 0.0;
  f->has_last = 1;
  f->last = th_d;
  *th_d_out = th_d;
}

/* Traffic.step: IDM (8a) of every TV behind its leader in its lane (the EV leads a
 * reacting TV once its body is in the TV's lane ahead of it), semi-implicit Euler. */
static void sgf_traffic(sgf_t* f, double dt, double kappa, double ev_s, double ev_ey,
                        double ev_v) {
  const double* P = f->P;
  int n = f->n;
  if (n == 0) return;
  double lw = P[SGF_P_LANE_WIDTH], len = P[SGF_P_LENGTH], half = 0.5 * P[SGF_P_WIDTH];
  int ev_lo = sgf_lane_of(lw, ev_ey - half + 1e-12); /* road.body_lanes */
  int ev_hi = sgf_lane_of(lw, ev_ey + half - 1e-12);
  for (int i = 0; i < n; ++i) {
    /* models.idm.preceding: the next vehicle of its lane in a stable sort on s */
    int lead = -1;
    for (int j = 0; j < n; ++j) {
      if (j == i || f->lane[j] != f->lane[i]) continue;
      int after = f->s[j] > f->s[i] || (f->s[j] == f->s[i] && j > i);
      if (!after) continue;
      if (lead < 0 || f->s[j] < f->s[lead] || (f->s[j] == f->s[lead] && j < lead)) lead = j;
    }
    double gap = INFINITY, vl = f->v[i];
    if (lead >= 0) {
      gap = f->s[lead] - f->s[i] - len;
      vl = f->v[lead];
    }
    if (f->lane[i] >= ev_lo && f->lane[i] <= ev_hi) {
      double g_ev = ev_s - f->s[i] - len;
      if (f->reacts[i] && ev_s > f->s[i] && g_ev < gap) {
        gap = g_ev;
        vl = ev_v;
      }
    }
    f->gap[i] = gap;
    f->vl[i] = vl;
  }
  double ia = P[SGF_P_IDM_A], ib = P[SGF_P_IDM_B], sab = 2.0 * sqrt(ia * ib);
  for (int i = 0; i < n; ++i) { /* models.idm.idm_accel */
    double v = f->v[i];
    double free_ = 1.0 - pow((v > 0.0 ? v : 0.0) / f->v_des[i], P[SGF_P_IDM_DELTA]);
    double acc;
    int has = isfinite(f->gap[i]);
    double vl = has ? f->vl[i] : 0.0;
    double dv = v - vl;
    double d = P[SGF_P_IDM_T] * v + v * dv / sab;
    double d_star = P[SGF_P_IDM_D0] + (0.0 > d ? 0.0 : d); /* (8b) */
    double g = has ? (f->gap[i] > 1e-3 ? f->gap[i] : 1e-3) : 1.0;
    double q = d_star / g;
    acc = ia * (free_ - (has ? q * q : 0.0)); /* (8a) */
    f->acc[i] = acc > -P[SGF_P_IDM_BMAX] ? acc : -P[SGF_P_IDM_BMAX];
  }
  for (int i = 0; i < n; ++i) {
    double vn = f->v[i] + dt * f->acc[i];
    f->v[i] = vn > 0.0 ? vn : 0.0;
    double sfac = 1.0 / (1.0 - kappa * (f->lane[i] * lw)); /* (1f) at e_psi = 0 */
    f->s[i] = f->s[i] + dt * f->v[i] * sfac;
  }
}

/* n fine steps from step k0 with the held requests move[0..n-1] [Nm] and the curvature at
 * each step kappa[0..n-1] [1/m]. Writes rows k0..k0+n of the state traces (x_tr: NX per
 * row, tvs_tr/tvv_tr: n_tv per row) and rows k0..k0+n-1 of the input traces. Returns -1, or
 * the index j < n of the step after which the state left |x_i| <= 1e6 (the state is then
 * the diverged one, the traces filled up to row k0 + j). */
int sgf_run(sgf_t* f, int k0, int n, const double* move, const double* kappa, double* x_tr,
            double* tvs_tr, double* tvv_tr, double* tauc_tr, double* taucmd_tr,
            double* taud_tr, unsigned char* ovr_tr) {
  const double* P = f->P;
  double dt = P[SGF_P_DT], gain = P[SGF_P_GAIN];
  int nt = f->n;
  const double* arg[1] = {f->in};
  double* res[1] = {f->out};
  for (int j = 0; j < n; ++j) {
    int k = k0 + j;
    double t = P[SGF_P_T0] + (double)k * dt;
    double* x = f->x;
    memcpy(x_tr + (size_t)k * SGF_NX, x, SGF_NX * sizeof(double));
    memcpy(tvs_tr + (size_t)k * nt, f->s, nt * sizeof(double));
    memcpy(tvv_tr + (size_t)k * nt, f->v, nt * sizeof(double));
    /* EPS.apply: the monitor, then the motor */
    double tau_cmd = sg_monitor_filter(&f->mon, t, move[j], f->tau_d_meas, x[X_VX], 1, 0);
    double tau_c = gain * tau_cmd;
    double th_d, th_d_dot;
    sgf_intent(f, t, x, tau_c, dt, &th_d, &th_d_dot);
    double* in = f->in;
    memcpy(in, x, SGF_NX * sizeof(double));
    in[SGF_NX] = tau_c;
    in[SGF_NX + 1] = th_d;
    in[SGF_NX + 2] = th_d_dot;
    in[SGF_NX + 3] = P[SGF_P_ARM_K];
    in[SGF_NX + 4] = P[SGF_P_ARM_B];
    in[SGF_NX + 5] = P[SGF_P_ARM_J];
    in[SGF_NX + 6] = P[SGF_P_ARM_COMP];
    in[SGF_NX + 7] = kappa[j];
    sgf_plant(arg, res, f->iw, f->w, 0);
    double tau_d = f->out[SGF_NX];
    f->tau_d_meas = tau_d;
    f->tau_last = tau_cmd;
    double ev_v = x[X_VX] * cos(x[X_EPSI]) - x[X_VY] * sin(x[X_EPSI]);
    sgf_traffic(f, dt, kappa[j], x[X_S], x[X_EY], ev_v);
    memcpy(f->x, f->out, SGF_NX * sizeof(double));
    tauc_tr[k] = tau_c;
    taucmd_tr[k] = tau_cmd;
    taud_tr[k] = tau_d;
    ovr_tr[k] = (unsigned char)(f->mon.overridden != 0);
    for (int i = 0; i < SGF_NX; ++i)
      if (!(fabs(f->x[i]) <= 1.0e6)) return j; /* NaN fails the comparison too */
  }
  int k = k0 + n;
  memcpy(x_tr + (size_t)k * SGF_NX, f->x, SGF_NX * sizeof(double));
  memcpy(tvs_tr + (size_t)k * nt, f->s, nt * sizeof(double));
  memcpy(tvv_tr + (size_t)k * nt, f->v, nt * sizeof(double));
  return -1;
}

/* What the run did, for its record: out[0..SGF_NX-1] the state now, then the driver's
 * felt and yield times [s] (NaN: never) and target lane [-], then the monitor's counters
 * (steps, abs_clips, rate_limited, window_limited, bad_inputs, clock_faults, overrides,
 * override_s [s]). */
void sgf_report(const sgf_t* f, double* out) {
  memcpy(out, f->x, SGF_NX * sizeof(double));
  out[SGF_NX] = f->has_felt ? f->t_felt : NAN;
  out[SGF_NX + 1] = f->has_yield ? f->t_yield : NAN;
  out[SGF_NX + 2] = f->target_lane;
  const sg_monitor_t* m = &f->mon;
  out[SGF_NX + 3] = (double)m->steps;
  out[SGF_NX + 4] = (double)m->abs_clips;
  out[SGF_NX + 5] = (double)m->rate_limited;
  out[SGF_NX + 6] = (double)m->window_limited;
  out[SGF_NX + 7] = (double)m->bad_inputs;
  out[SGF_NX + 8] = (double)m->clock_faults;
  out[SGF_NX + 9] = (double)m->overrides;
  out[SGF_NX + 10] = m->override_s;
}
