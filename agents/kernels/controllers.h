/* The closed loops' controllers (arena/classic/balancer.py, numbers an input), written into
   controllers.c by casadi 3.8.2's code generator (python -m agents.kernels.generate; do not
   edit). Each takes casadi's calling convention; agents._compiled runs them through
   integrate.c when its own derivation has the instruction list whose sha256 is given. */
#ifndef PB_CONTROLLERS_H
#define PB_CONTROLLERS_H

#define PB_CONTROLLERS_CASADI_VERSION "3.8.2"

/* pb_ctrl_balancer_standup:(i0[4],i1[4],i2[2],i3[15])->(o0,o1[2],o2), instructions sha256 ab6d2beddbf4cfd7c8e310cc50dbb70ba58e3c7e4653513696e554769d9ceb40 */
int pb_ctrl_balancer_standup(const double** arg, double** res, long long* iw, double* w, int mem);

#endif
