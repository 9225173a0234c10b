/* W2 of benchmarks/README.md through MuJoCo's C API: mj_step with its RK4 at dt, the
 * computed-torque law as a C control callback (mjcb_control), what a C user of MuJoCo
 * writes.
 *
 *   law    qfrc_applied = M(q) a + qfrc_bias,  a = q̈_d + Kd (q̇_d - q̇) + Kp (q_d - q),
 *          q_d = q0 + 0.5 sin t per joint; M a by mj_mulM, M and the bias those MuJoCo
 *          computed for the stage (the callback runs inside every RK4 stage's forward pass)
 *
 * The whole run is timed (CLOCK_MONOTONIC, and the process CPU time), best of repeats;
 * one JSON object per line on stdout.
 *
 *   w2_mujoco MODEL.xml|.urdf gx,gy,gz q0_1,q0_2,... T dt kp kd repeats
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <mujoco/mujoco.h>

#define NMAX 32

static double Q0[NMAX], KP, KD, ACC[NMAX];

static void law(const mjModel * m, mjData * d) {
  const double s = sin(d->time), c = cos(d->time);
  for (int i = 0; i < m->nv; ++i)
    ACC[i] = -0.5 * s + KP * (Q0[i] + 0.5 * s - d->qpos[i]) + KD * (0.5 * c - d->qvel[i]);
  mj_mulM(m, d, d->qfrc_applied, ACC);
  for (int i = 0; i < m->nv; ++i) d->qfrc_applied[i] += d->qfrc_bias[i];
}

static double now(clockid_t id) {
  struct timespec ts;
  clock_gettime(id, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

static int parse(const char * s, double * out, int nmax) {
  int n = 0;
  char * buf = strdup(s);
  for (char * tok = strtok(buf, ","); tok && n < nmax; tok = strtok(NULL, ",")) out[n++] = atof(tok);
  free(buf);
  return n;
}

static void run(const mjModel * m, mjData * d, long steps) {
  mj_resetData(m, d);
  for (int i = 0; i < m->nq; ++i) d->qpos[i] = Q0[i];
  for (long k = 0; k < steps; ++k) mj_step(m, d);
}

int main(int argc, char ** argv) {
  if (argc != 9) {
    printf("{\"event\": \"error\", \"error\": \"usage: w2_mujoco MODEL gx,gy,gz q0 T dt kp kd repeats\"}\n");
    return 2;
  }
  char err[1000] = "";
  mjModel * m = mj_loadXML(argv[1], NULL, err, sizeof err);
  if (!m) {
    printf("{\"event\": \"error\", \"error\": \"mj_loadXML: %s\"}\n", err);
    return 2;
  }
  double g[3];
  if (parse(argv[2], g, 3) != 3 || parse(argv[3], Q0, NMAX) != m->nq || m->nq != m->nv) {
    printf("{\"event\": \"error\", \"error\": \"gravity needs 3 numbers, q0 %d\"}\n", m->nq);
    return 2;
  }
  const double T = atof(argv[4]), dt = atof(argv[5]);
  KP = atof(argv[6]);
  KD = atof(argv[7]);
  const int repeats = atoi(argv[8]);
  const long steps = lround(T / dt);
  for (int i = 0; i < 3; ++i) m->opt.gravity[i] = g[i];
  m->opt.timestep = T / steps;
  m->opt.integrator = mjINT_RK4;
  mjData * d = mj_makeData(m);
  mjcb_control = law;
  run(m, d, steps < 50 ? steps : 50); /* warm up */
  double best = INFINITY, best_cpu = 0.0;
  for (int r = 0; r < repeats; ++r) {
    const double c0 = now(CLOCK_PROCESS_CPUTIME_ID), t0 = now(CLOCK_MONOTONIC);
    run(m, d, steps);
    const double t1 = now(CLOCK_MONOTONIC), c1 = now(CLOCK_PROCESS_CPUTIME_ID);
    if (t1 - t0 < best) best = t1 - t0, best_cpu = c1 - c0;
  }
  printf("{\"event\": \"w2\", \"mujoco\": \"%s\", \"nv\": %d, \"sim_time\": %.17g, \"steps\": %ld, "
         "\"repeats\": %d, \"wall_s\": %.9g, \"cpu_s\": %.9g, \"ns_per_step\": %.6g, \"q_final\": [",
         mj_versionString(), m->nv, T, steps, repeats, best, best_cpu, 1e9 * best / steps);
  for (int i = 0; i < m->nq; ++i) printf("%s%.17g", i ? ", " : "", d->qpos[i]);
  printf("]}\n");
  mj_deleteData(d);
  mj_deleteModel(m);
  return 0;
}
