/* Batched evaluation, RK4 integration and closed loops of casadi functions (integrate.c;
   agents/_compiled.py holds the numpy specification they are tested against). The
   functions' ctypes signatures, the descriptor layout (PB_F_*, PB_L_*) and the
   instruction set (PB_OP_*) are read from this header by agents._compiled. */
#ifndef PB_INTEGRATE_H
#define PB_INTEGRATE_H

/* A function in casadi's calling convention int f(arg, res, iw, w, mem), described by an
   int64 array F. F[PB_F_FN] is the address of a generated function (model_*.c), or 0:
   then integrate.c interprets the function's instruction list, F[PB_F_PROGRAM] the
   address of F[PB_F_N_INSTRUCTIONS] instructions of one uint64 each, the PB_OP_* code
   in bits 0-7 and three 16-bit operands o, a, b from bit 16 on: w[o] = w[a] op w[b]
   (an output: res[o][a] = w[b]); bit 8 (9) set: a (b) is the previous instruction's o. Casadi's constants and inputs are no instructions:
   F[PB_F_N_CONSTANTS] doubles at F[PB_F_CONSTANTS] are copied into w from
   w[F[PB_F_CONSTANT_SLOT]] on, and each of the F[PB_F_N_GATHER] uint64 at
   F[PB_F_GATHER] (slot in bits 0-15, input in 16-31, its nonzero from bit 32) reads one
   input value into its slot, before the instructions run. Then the sizes of the work
   arrays (PB_F_SZ_W: every slot), the length of the first output, and for an RK4 step
   (x, u, p, h) -> x_next the switching surface |x[GUARD_STATE]| = p[GUARD_PARAM]. */
enum {
  PB_F_FN, PB_F_PROGRAM, PB_F_N_INSTRUCTIONS, PB_F_CONSTANTS, PB_F_N_CONSTANTS, PB_F_CONSTANT_SLOT, PB_F_GATHER,
  PB_F_N_GATHER, PB_F_SZ_ARG, PB_F_SZ_RES, PB_F_SZ_IW, PB_F_SZ_W, PB_F_NNZ_OUT, PB_F_GUARD_STATE, PB_F_GUARD_PARAM,
  PB_F_SIZE
};

/* The interpreter's instructions: casadi's operations of the same names, each evaluated
   by the C expression casadi's code generator writes for it. */
enum {
  PB_OP_CONST, PB_OP_INPUT, PB_OP_OUTPUT, PB_OP_ADD, PB_OP_SUB, PB_OP_MUL, PB_OP_DIV, PB_OP_FMAX, PB_OP_FMIN,
  PB_OP_POW, PB_OP_ATAN2, PB_OP_LT, PB_OP_LE, PB_OP_EQ, PB_OP_NE, PB_OP_IF_ELSE_ZERO, PB_OP_NEG, PB_OP_SQ,
  PB_OP_TWICE, PB_OP_SIN, PB_OP_COS, PB_OP_TAN, PB_OP_EXP, PB_OP_LOG, PB_OP_SQRT, PB_OP_FABS, PB_OP_SIGN,
  PB_OP_INV, PB_OP_ASSIGN, PB_OP_NOT
};

/* A closed loop, described by an int64 array L: the addresses of the step's and the
   controller's descriptors F, of the controller parameters theta (n, n_theta), and the
   sizes of the noise rows and of the controller's memory. */
enum { PB_L_STEP, PB_L_CONTROLLER, PB_L_THETA, PB_L_N_THETA, PB_L_N_NOISE, PB_L_N_MEMORY, PB_L_SIZE };

/* How close (rad) to the switching surface a split RK4 step lands. */
#define PB_SURFACE_TOL 1e-12

/* out row i (F[PB_F_NNZ_OUT] values) = F(row i of each input); input j's row i starts
   at ins[j] + i * strides[j]. Returns 1 if a call failed. */
int pb_batch(const long long* F, long long n, const double* const* ins, const long long* strides, double* out);

/* Each row x advanced by reps RK4 steps F(x, u, p, h) with u held, a step that crosses
   the switching surface split at the crossing; ins = {x, u, p, &h}. */
int pb_step(const long long* F, long long n, long long reps, const double* const* ins, const long long* strides,
    double* out);

/* The closed loop of L's controller (x, noise, c, theta) -> (u, c_next, r) and step:
   per row and each of T periods the controller sees the state and that period's noise
   row, r is summed into ret, the state advances by reps steps of length h, and a state
   that turns non-finite is not taken (counted in rejected). loop is L's address (in
   the place of theta, which L holds), as arena/kernels/world_step.c passes it. */
int pb_loop(long long n, long long T, long long reps, double h, const double* x0, const double* c0,
    const double* loop, const double* noise, const double* p, long long p_stride, double* ret, double* trace,
    double* utrace, double* cfinal, double* rejected);

#endif
