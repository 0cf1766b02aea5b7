/* The camera geometry kernels: polygon clipping and projection, fillPoly points, the
   analytic vision features and the QR pair geometry (arena/sensors/_geometry.py,
   camera.py, blobs.py and qr.py hold the numpy specification they are tested against). The
   functions' ctypes signatures are read from this header
   (agents._compiled.kernel_library). */
#ifndef PB_GEOMETRY_H
#define PB_GEOMETRY_H

int pb_polygons(long n, long k, const double* verts, const long* nv, const long* cam_of, const double* cams,
    long n_pl, const double* planes, double F, double W, double H, long cap, double* uv, long* count, double*
    stats, double* work);

int pb_analytic(long n, const double* x, const long* screens, const unsigned char* alive, const long* room,
    long n_cam, const long* cam_robot, long n_static, long k_static, const double* static_verts, const long*
    static_room, const double* geom, long k_red, const double* red_uv, long k_blue, const double* blue_uv,
    const long* col, long n_pl, const double* planes, double F, double W, double H, double view_range, long
    n_col, const double* scales, long cap, double* out, double* work);

int pb_qr(long n, const double* x, const long* room, const long* screens, long n_rec, const long* rec, long
    n_snd, const long* snd, const long* mods, const double* geom, const double* cam, unsigned char* ok,
    double* dist, unsigned char* inside, double* pitch, double* angle, long* best);

void pb_points(long n, long cap, const double* uv, const long* count, double W, double H, int* pts, unsigned
    char* show);

#endif
