/* The yaw model's functions (agents/model.py, parameters an input), written into
   model_yaw.c by casadi 3.8.2's code generator (python -m agents.kernels.generate; do not
   edit). Each takes casadi's calling convention; agents._compiled runs them through
   integrate.c when its own derivation has the instruction list whose sha256 is given. */
#ifndef PB_MODEL_YAW_H
#define PB_MODEL_YAW_H

#define PB_MODEL_YAW_CASADI_VERSION "3.8.2"

/* pb_f_yaw:(x[8],u[2],p[15])->(xdot[8]), instructions sha256 74c3f17f4de8fb6717b594200b89ed583031bb8792fa956ed17d56e3c37b11a6 */
int pb_f_yaw(const double** arg, double** res, long long* iw, double* w, int mem);

/* pb_energy_yaw:(x[8],p[15])->(energy), instructions sha256 bea553f23cd14a7c440af1307ce3c9c88edb2e2d6f594d9f42f1ce87ccbeb112 */
int pb_energy_yaw(const double** arg, double** res, long long* iw, double* w, int mem);

/* pb_step_yaw:(x[8],u[2],p[15],dt)->(x_next[8]), instructions sha256 1b383dcd2d8b848a9a22ac0c91bbb74167acec4433ae24c756c16759352a71d7 */
int pb_step_yaw(const double** arg, double** res, long long* iw, double* w, int mem);

/* pb_step_motor_yaw:(x[8],u[2],p[20],dt)->(x_next[8]), instructions sha256 6e5a2134b26a0468d7b867d8198933d7277967d3f9521709f88052e2c3c27354 */
int pb_step_motor_yaw(const double** arg, double** res, long long* iw, double* w, int mem);

#endif
