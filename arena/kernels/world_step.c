/* The world step's bookkeeping around pymunk: see world_step.h. */
#include <math.h>
#include <string.h>

#include "world_step.h"

typedef int (*pb_loop_t)(long long, long long, long long, double, const double*, const double*, const double*,
                         const double*, const double*, long long, double*, double*, double*, double*, double*);

/* The constant arguments of a world, packed once (I: integers and addresses, D: reals). */
enum { I_N, I_NB, I_ORDER, I_LOOP, I_LOOP_INTS, I_LOOP_PTRS, I_DIVERGED, I_CONTACT, I_PM, I_PM_GOT, I_MEMORY };
enum { D_H, D_INV_DT, D_WHEEL_R, D_HALF, D_PLATE_R, D_UPRIGHT, D_UP_RAD, D_UP_RATE };
#define ADDR(T, v) ((T)(size_t)(v))

/* Before pymunk. With a kernel (I_LOOP, its integer arguments n, T, substeps, p_stride,
   h and its ten array addresses x0, c0, theta, noise, p, returns, states, inputs,
   memory, rejected): its inputs are filled (commands c_L, c_R and charging per robot,
   the state x, the energy) and it runs. Then: the kernel's states for the living (the
   dead keep x_old), the motors' power, the diverged flags, alive copied from
   alive_old, and pymunk's body records (angle, position, velocity, spin) of the nb
   bodies in pymunk's order: the old pose and the velocity that realizes the model's
   proposal, (new - old) * inv_dt. Returns the kernel's failure code. */
int pb_world_before(const long long* I, const double* D, const double* commands, const unsigned char* charging,
                    const double* x, const double* energy_now, const unsigned char* alive_old, double* x_new,
                    double* motor_w, unsigned char* alive) {
  const long n = (long)I[I_N], nb = (long)I[I_NB];
  const long* order = ADDR(const long*, I[I_ORDER]);
  const long long* li = ADDR(const long long*, I[I_LOOP_INTS]);
  const unsigned long long* lp = ADDR(const unsigned long long*, I[I_LOOP_PTRS]);
  unsigned char* diverged = ADDR(unsigned char*, I[I_DIVERGED]);
  double* pm = ADDR(double*, I[I_PM]);
  double* x_old = ADDR(double*, lp[0]);
  const double* states = ADDR(const double*, lp[6]);
  const double* ret = ADDR(const double*, lp[5]);
  const double* rejected = ADDR(const double*, lp[9]);
  const double inv_dt = D[D_INV_DT];
  long i, p;
  if (I[I_LOOP]) {
    double* e_in = ADDR(double*, lp[1]);
    double* inputs = ADDR(double*, lp[3]);
    int rc;
    for (i = 0; i < n; ++i) {
      inputs[3 * i] = commands[2 * i];
      inputs[3 * i + 1] = commands[2 * i + 1];
      inputs[3 * i + 2] = charging[i] ? 1.0 : 0.0;
      e_in[i] = energy_now[i];
    }
    memcpy(x_old, x, 8 * n * sizeof(double));
    rc = ADDR(pb_loop_t, I[I_LOOP])(li[0], li[1], li[2], D[D_H], x_old, e_in, ADDR(const double*, lp[2]), inputs,
                                   ADDR(const double*, lp[4]), li[3], ADDR(double*, lp[5]), ADDR(double*, lp[6]),
                                   ADDR(double*, lp[7]), ADDR(double*, lp[8]), ADDR(double*, lp[9]));
    if (rc) return rc;
  }
  for (i = 0; i < n; ++i) {
    alive[i] = alive_old[i];
    if (alive[i]) { memcpy(x_new + 8 * i, states + 8 * i, 8 * sizeof(double)); motor_w[i] = ret[i]; }
    else { memcpy(x_new + 8 * i, x_old + 8 * i, 8 * sizeof(double)); motor_w[i] = 0.0; }
    if (rejected[i] > 0) diverged[i] = 1;
  }
  for (p = 0; p < nb; ++p) {
    const double* o = x_old + 8 * order[p];
    const double* w = x_new + 8 * order[p];
    double* b = pm + 6 * p;
    b[0] = o[4]; b[1] = o[6]; b[2] = o[7];
    b[3] = (w[6] - o[6]) * inv_dt; b[4] = (w[7] - o[7]) * inv_dt; b[5] = (w[4] - o[4]) * inv_dt;
  }
  return 0;
}

/* After pymunk (its records copied to I_PM_GOT): its poses are authoritative; a body it
   moved off the proposal (by more than 1e-9) gets phi_dot = (v . heading) / r and its
   spin as psi_dot, and is flagged in contact. Then the encoder rates, the batteries
   (the kernel's energy for the living, who died), who charges (alive, the axle within
   plate_r of one of the n_plates plates, |theta| <= upright) and who stands (the
   stand-up reward's |theta| < up_rad, |theta_dot| < up_rate). Returns how many died. */
long pb_world_after(const long long* I, const double* D, double* x, double* rates, const double* energy_old,
                    unsigned char* alive, double* energy, unsigned char* died, unsigned char* charging,
                    unsigned char* stands, long n_plates, const double* plates) {
  const long n = (long)I[I_N], nb = (long)I[I_NB];
  const long* order = ADDR(const long*, I[I_ORDER]);
  const double* got = ADDR(const double*, I[I_PM_GOT]);
  const double* energy_kernel = ADDR(const double*, I[I_MEMORY]);
  unsigned char* contact = ADDR(unsigned char*, I[I_CONTACT]);
  const double wheel_r = D[D_WHEEL_R], half = D[D_HALF];
  long i, p, k, deaths = 0;
  memset(contact, 0, n);
  for (p = 0; p < nb; ++p) {
    double* xi = x + 8 * order[p];
    const double* g = got + 6 * p;
    int moved = fabs(g[0] - xi[4]) > 1e-9 || fabs(g[1] - xi[6]) > 1e-9 || fabs(g[2] - xi[7]) > 1e-9;
    xi[4] = g[0]; xi[6] = g[1]; xi[7] = g[2];
    if (moved) {
      xi[1] = (g[3] * cos(xi[4]) + g[4] * sin(xi[4])) / wheel_r;
      xi[5] = g[5];
      contact[order[p]] = 1;
    }
  }
  for (i = 0; i < n; ++i) {
    const double* xi = x + 8 * i;
    double best = INFINITY;
    rates[2 * i] = (xi[1] - xi[3]) - half * xi[5];
    rates[2 * i + 1] = (xi[1] - xi[3]) + half * xi[5];
    energy[i] = alive[i] ? energy_kernel[i] : energy_old[i];
    died[i] = alive[i] && energy[i] <= 0;
    if (died[i]) { alive[i] = 0; ++deaths; }
    for (k = 0; k < n_plates; ++k) {
      double d0 = xi[6] - plates[2 * k], d1 = xi[7] - plates[2 * k + 1];
      double d = sqrt(d0 * d0 + d1 * d1);
      if (d < best) best = d;
    }
    charging[i] = alive[i] && best <= D[D_PLATE_R] && fabs(xi[2]) <= D[D_UPRIGHT];
    stands[i] = fabs(xi[2]) < D[D_UP_RAD] && fabs(xi[3]) < D[D_UP_RATE];
  }
  return deaths;
}

/* The observation of :mod:`agents.observation` (n x (6 + nb) float32): theta,
   theta_dot, the encoder rates, the lit LEDs / n_leds (ceil of n_leds E / E_max rounded
   to 12 decimals, as numpy rounds; n_leds is agents.observation.BATTERY_LEDS), charging,
   then the vision block (n x nb). */
void pb_observe(long n, const double* x, const double* rates, const double* energy, double capacity, long n_leds,
                const unsigned char* charging, long nb, const double* block, float* out) {
  long i, k, w = 6 + nb;
  for (i = 0; i < n; ++i) {
    float* o = out + w * i;
    double lit = (double)n_leds * (energy[i] / capacity);
    float leds = (float)ceil(nearbyint(lit * 1e12) / 1e12);
    o[0] = (float)x[8 * i + 2]; o[1] = (float)x[8 * i + 3];
    o[2] = (float)rates[2 * i]; o[3] = (float)rates[2 * i + 1];
    o[4] = leds; o[4] /= (float)n_leds;
    o[5] = charging[i] ? 1.0f : 0.0f;
    for (k = 0; k < nb; ++k) o[6 + k] = (float)block[nb * i + k];
  }
}

/* 1 when all m values are finite (no floating-point flags raised), else 0. */
int pb_all_finite(long m, const double* v) {
  long i;
  for (i = 0; i < m; ++i) if (!isfinite(v[i])) return 0;
  return 1;
}

/* The vision block of m (robot, colour) features (m x 6: visible, c_x, c_y, area, D,
   delta) into m x 5 (visible, c_x, c_y, D, delta), an invisible target reading the
   thesis's substitutes (c_x = delta = inv_cx times the sign of the last visible value,
   kept in last_sign m x 2; c_y = 0; D = inv_d). */
void pb_block(long m, const double* vis, double* last_sign, double* block, double inv_cx, double inv_d) {
  long j;
  for (j = 0; j < m; ++j) {
    const double* v = vis + 6 * j;
    double* s = last_sign + 2 * j;
    double* b = block + 5 * j;
    int seen = v[0] > 0;
    if (seen && v[1] != 0) s[0] = v[1] > 0 ? 1.0 : -1.0;
    if (seen && v[5] != 0) s[1] = v[5] > 0 ? 1.0 : -1.0;
    b[0] = seen;
    b[1] = seen ? v[1] : inv_cx * s[0];
    b[2] = seen ? v[2] : 0.0;
    b[3] = seen ? v[4] : inv_d;
    b[4] = seen ? v[5] : inv_cx * s[1];
  }
}
