/* The planar model's functions (agents/model.py, parameters an input), written into
   model_planar.c by casadi 3.8.2's code generator (python -m agents.kernels.generate; do not
   edit). Each takes casadi's calling convention; agents._compiled runs them through
   integrate.c when its own derivation has the instruction list whose sha256 is given. */
#ifndef PB_MODEL_PLANAR_H
#define PB_MODEL_PLANAR_H

#define PB_MODEL_PLANAR_CASADI_VERSION "3.8.2"

/* pb_f_planar:(x[4],u,p[15])->(xdot[4]), instructions sha256 498ac40979760a8d466edd580e80c1e1f7f67a820fb0f0789954743df357e591 */
int pb_f_planar(const double** arg, double** res, long long* iw, double* w, int mem);

/* pb_energy_planar:(x[4],p[15])->(energy), instructions sha256 76a01bab861f0c395a02b00dd544ef2e9a7de0cf4876ba48c21446c6cfc92837 */
int pb_energy_planar(const double** arg, double** res, long long* iw, double* w, int mem);

/* pb_step_planar:(x[4],u,p[15],dt)->(x_next[4]), instructions sha256 e4511b735a9ac9aa168c70676f34d3d1d0256e47b91613628ed2df0f72f50365 */
int pb_step_planar(const double** arg, double** res, long long* iw, double* w, int mem);

#endif
