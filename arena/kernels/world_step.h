/* The world step's compiled bookkeeping around pymunk (arena/world.py is its numpy
   specification; tests/arena/test_world.py checks them bit for bit). The functions'
   ctypes signatures are read from this header (agents._compiled.kernel_library). */
#ifndef PB_WORLD_STEP_H
#define PB_WORLD_STEP_H

int pb_world_before(const long long* I, const double* D, const double* commands, const unsigned char*
    charging, const double* x, const double* energy_now, const unsigned char* alive_old, double* x_new,
    double* motor_w, unsigned char* alive);

long pb_world_after(const long long* I, const double* D, double* x, double* rates, const double* energy_old,
    unsigned char* alive, double* energy, unsigned char* died, unsigned char* charging, unsigned char* stands,
    long n_plates, const double* plates);

void pb_observe(long n, const double* x, const double* rates, const double* energy, double capacity, long n_leds,
    const unsigned char* charging, long nb, const double* block, float* out);

int pb_all_finite(long m, const double* v);

void pb_block(long m, const double* vis, double* last_sign, double* block, double inv_cx, double inv_d);

#endif
