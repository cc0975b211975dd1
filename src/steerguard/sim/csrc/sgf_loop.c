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
 * On a road profile (params.RoadProfile, set by sgf_set_road) the curvature of the plant
 * (1d), (1f), the driver's lane centres, his steady hold of the curvature and his lane
 * when he yields, and the TVs' lane centres and (1f) factors are the lookups of road.py
 * along s, operation for operation (RoadProfile.at's clamped linear interpolation, and
 * np.interp where road.py reads an array). Recorded traffic ([replay], not reactive) does
 * not depend on the EV: steerguard.sim.fast fills its rows of the log, it never enters
 * here.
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
  double *tey, *tsf; /* [n] e_y of each TV [m] and its (1f) factor [-] (road profile) */
  /* the road profile: pm samples (none when pm == 0), prows boundary rows */
  int pm, prows, plr, pll;
  double *ps, *pk, *pb; /* s [m], kappa [1/m], boundaries [m] (prows x pm, row-major) */
  double theta_ff, s_drv; /* the driver's hold [rad] and where he is [m] (Driver._s) */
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

static int sgf_bisect_right(const double* a, int n, double x) { /* bisect.bisect_right */
  int lo = 0, hi = n;
  while (lo < hi) {
    int mid = (lo + hi) / 2;
    if (x < a[mid])
      hi = mid;
    else
      lo = mid + 1;
  }
  return lo;
}

/* RoadProfile.at: the interval i and weight *w of s [m], clamped to the samples. */
static int sgf_at(const sgf_t* f, double s, double* w) {
  const double* ss = f->ps;
  int m = f->pm;
  double x = ss[0] > s ? ss[0] : s; /* max(float(s), ss[0]) */
  x = ss[m - 1] < x ? ss[m - 1] : x; /* min(..., ss[-1]) */
  int i = sgf_bisect_right(ss, m, x) - 1;
  if (i > m - 2) i = m - 2;
  *w = (x - ss[i]) / (ss[i + 1] - ss[i]);
  return i;
}

static double sgf_kappa_at(const sgf_t* f, double s) { /* road.curvature_at, scalar s */
  double w;
  int i = sgf_at(f, s, &w);
  return (1.0 - w) * f->pk[i] + w * f->pk[i + 1];
}

/* np.interp(x, xp, fp) as NumPy computes it (clamped at the ends). */
static double sgf_np_interp(const double* xp, const double* fp, int n, double x) {
  if (isnan(x)) return x;
  if (x < xp[0]) return fp[0];
  if (x > xp[n - 1]) return fp[n - 1];
  int j = sgf_bisect_right(xp, n, x) - 1;
  if (j == n - 1 || xp[j] == x) return fp[j];
  double slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j]);
  double r = slope * (x - xp[j]) + fp[j];
  if (isnan(r)) {
    r = slope * (x - xp[j + 1]) + fp[j + 1];
    if (isnan(r) && fp[j] == fp[j + 1]) r = fp[j];
  }
  return r;
}

static double sgf_edge(const sgf_t* f, int r, int i, double w) { /* a boundary row at s */
  const double* row = f->pb + (size_t)r * f->pm;
  return (1.0 - w) * row[i] + w * row[i + 1];
}

/* road.lane_span: right and left edge [m] of lane `lane` at s [m]. */
static void sgf_lane_span(const sgf_t* f, int lane, double s, double* lo, double* hi) {
  double lw = f->P[SGF_P_LANE_WIDTH];
  if (f->pm == 0) {
    double c = lane * lw;
    *lo = c - 0.5 * lw;
    *hi = c + 0.5 * lw;
    return;
  }
  int j = lane + f->plr, last = f->prows - 1;
  double w;
  int i = sgf_at(f, s, &w);
  if (j < 0) { /* beyond the outermost boundaries: virtual lanes of the nominal width */
    double e = sgf_edge(f, 0, i, w);
    *lo = e + j * lw;
    *hi = e + (j + 1) * lw;
  } else if (j >= last) {
    double e = sgf_edge(f, last, i, w);
    *lo = e + (j - last) * lw;
    *hi = e + (j - last + 1) * lw;
  } else {
    *lo = sgf_edge(f, j, i, w);
    *hi = sgf_edge(f, j + 1, i, w);
  }
}

static double sgf_lane_centre(const sgf_t* f, int lane, double s) { /* road.lane_centre */
  if (f->pm == 0) return lane * f->P[SGF_P_LANE_WIDTH];
  double lo, hi;
  sgf_lane_span(f, lane, s, &lo, &hi);
  return 0.5 * (lo + hi);
}

static int sgf_lane_at(const sgf_t* f, double ey, double s) { /* road.lane_of at s */
  double lw = f->P[SGF_P_LANE_WIDTH];
  if (f->pm == 0) return sgf_lane_of(lw, ey);
  double w;
  int i = sgf_at(f, s, &w), last = f->prows - 1;
  double b0 = sgf_edge(f, 0, i, w), bl = sgf_edge(f, last, i, w);
  if (ey < b0) return -f->plr - (int)ceil((b0 - ey) / lw - 1e-9);
  if (ey >= bl) return f->pll + 1 + (int)floor((ey - bl) / lw + 1e-9);
  int k = 0; /* bisect_right on the (ordered) boundaries */
  while (k <= last && !(ey < sgf_edge(f, k, i, w))) ++k;
  return k - 1 - f->plr;
}

/* Traffic._follow_profile: each TV at its lane's centre at its s, the (1f) factor there. */
static void sgf_follow_profile(sgf_t* f) {
  for (int i = 0; i < f->n; ++i) {
    f->tey[i] = sgf_lane_centre(f, f->lane[i], f->s[i]);
    f->tsf[i] = 1.0 / (1.0 - sgf_np_interp(f->ps, f->pk, f->pm, f->s[i]) * f->tey[i]);
  }
}

void sgf_reset(sgf_t* f) {
  memcpy(f->x, f->x0, sizeof f->x);
  for (int i = 0; i < f->n; ++i) {
    f->s[i] = f->s0[i];
    f->v[i] = f->v0[i];
  }
  f->tau_d_meas = f->tau_last = 0.0;
  f->theta_ff = f->P[SGF_P_THETA_FF];
  f->s_drv = 0.0;
  for (int i = 0; i < f->n; ++i) f->tey[i] = f->lane[i] * f->P[SGF_P_LANE_WIDTH];
  if (f->pm > 0) sgf_follow_profile(f);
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
  double* d = calloc(10 * (size_t)m, sizeof(double));
  if (f->lane == 0 || f->reacts == 0 || d == 0) {
    free(f->lane);
    free(f->reacts);
    free(d);
    free(f);
    return 0;
  }
  f->v_des = d, f->s0 = d + m, f->v0 = d + 2 * m, f->s = d + 3 * m, f->v = d + 4 * m;
  f->gap = d + 5 * m, f->vl = d + 6 * m, f->acc = d + 7 * m;
  f->tey = d + 8 * m, f->tsf = d + 9 * m;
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

/* The road profile (RoadProfile: m samples s [m], kappa [1/m], rows x m boundaries [m],
 * lanes_right and lanes_left [-]), copied; the run is reset. Returns 0, or -1 when out of
 * memory (the road stays the constant one). */
int sgf_set_road(sgf_t* f, int m, int rows, int lanes_right, int lanes_left, const double* s,
                 const double* kappa, const double* b) {
  double* d = malloc((size_t)(2 + rows) * m * sizeof(double));
  if (d == 0) return -1;
  free(f->ps);
  memcpy(d, s, m * sizeof(double));
  memcpy(d + m, kappa, m * sizeof(double));
  memcpy(d + 2 * m, b, (size_t)rows * m * sizeof(double));
  f->ps = d, f->pk = d + m, f->pb = d + 2 * m;
  f->pm = m, f->prows = rows, f->plr = lanes_right, f->pll = lanes_left;
  sgf_reset(f);
  return 0;
}

void sgf_free(sgf_t* f) {
  if (f == 0) return;
  free(f->ps);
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
  double e = sgf_dead_band(f->perceived[0] - sgf_lane_centre(f, lane, f->s_drv),
                           P[SGF_P_THR_EY]);
  double e_dot = sgf_dead_band(f->perceived[1], P[SGF_P_THR_RATE]);
  return f->theta_ff - P[SGF_P_G] * (P[SGF_P_W2] * e + P[SGF_P_ZW2] * e_dot);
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
  if (f->pm > 0) { /* the lane and the curvature where he is */
    f->s_drv = x[X_S];
    f->theta_ff = P[SGF_P_THETA_FF]
                  + P[SGF_P_FF_SLOPE] * (sgf_kappa_at(f, f->s_drv) - P[SGF_P_KAPPA0]);
  }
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
        f->target_lane = sgf_lane_at(f, x[X_EY], x[X_S]);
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
    th_d = f->theta_ff + sgf_sine(f, t);
    if (t < P[SGF_P_START]) th_d = sgf_lane_keeping(f, 0);
  } else {
    double bt = P[SGF_P_BLEND_TIME];
    double w = 1.0;
    if (!(bt <= 0.0)) {
      double r = (t - f->blend_from) / bt;
      w = r < 1.0 ? r : 1.0; /* min(1.0, r) */
    }
    double th_lk = sgf_lane_keeping(f, f->target_lane);
    th_d = w >= 1.0 ? th_lk : w * th_lk + (1 - w) * (f->theta_ff + sgf_sine(f, t));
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
  int ev_lo = sgf_lane_at(f, ev_ey - half + 1e-12, ev_s); /* road.body_lanes */
  int ev_hi = sgf_lane_at(f, ev_ey + half - 1e-12, ev_s);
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
    int in_ev = f->lane[i] >= ev_lo && f->lane[i] <= ev_hi;
    if (in_ev && f->pm > 0) { /* on a profile, a lane of width 0 there is not touched */
      double lo, hi;
      sgf_lane_span(f, f->lane[i], ev_s, &lo, &hi);
      in_ev = hi > lo;
    }
    if (in_ev) {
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
    double sfac = f->pm > 0 ? f->tsf[i] : 1.0 / (1.0 - kappa * (f->lane[i] * lw)); /* (1f) */
    f->s[i] = f->s[i] + dt * f->v[i] * sfac;
  }
  if (f->pm > 0) sgf_follow_profile(f);
}

/* n fine steps from step k0 with the held requests move[0..n-1] [Nm] and the curvature at
 * each step kappa[0..n-1] [1/m] (on a road profile: kappa(s) of the EV, kappa unread).
 * Writes rows k0..k0+n of the state traces (x_tr: NX per row, tvs_tr/tvv_tr/tvey_tr: n_tv
 * per row) and rows k0..k0+n-1 of the input traces. Returns -1, or
 * the index j < n of the step after which the state left |x_i| <= 1e6 (the state is then
 * the diverged one, the traces filled up to row k0 + j). */
int sgf_run(sgf_t* f, int k0, int n, const double* move, const double* kappa, double* x_tr,
            double* tvs_tr, double* tvv_tr, double* tvey_tr, double* tauc_tr, double* taucmd_tr,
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
    memcpy(tvey_tr + (size_t)k * nt, f->tey, nt * sizeof(double));
    /* World.advance: on a profile the curvature at the EV's s, (1d), (1f) */
    double kap = f->pm > 0 ? sgf_kappa_at(f, x[X_S]) : kappa[j];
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
    in[SGF_NX + 7] = kap;
    sgf_plant(arg, res, f->iw, f->w, 0);
    double tau_d = f->out[SGF_NX];
    f->tau_d_meas = tau_d;
    f->tau_last = tau_cmd;
    double ev_v = x[X_VX] * cos(x[X_EPSI]) - x[X_VY] * sin(x[X_EPSI]);
    sgf_traffic(f, dt, kap, x[X_S], x[X_EY], ev_v);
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
  memcpy(tvey_tr + (size_t)k * nt, f->tey, nt * sizeof(double));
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
