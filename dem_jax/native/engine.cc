// dem_jax native engine: n_steps velocity-Verlet steps of a 3D (or 2D) scene in one XLA FFI call.
//
// Same physics, same evaluation order and the same state layout as the JAX engine
// (dem_jax/integrate.py, laws/): normal linear | Hertz, viscous damping (clipped at zero or
// attractive), tangential none | regularized Coulomb | spring-slider with history, cohesion
// none | uniform | affine | Soulie capillary bridges of constant volume (grain-grain), walls
// of kinds plane | cylinder | shear_box | segment (2D) with per-axis drivers fixed |
// velocity | cyclic | after | force | ramp (a force-driven wall moves under its load,
// dem_jax/drivers.py), rigid clumps of grains (translation only) driven as the walls,
// mono/multi-periodic axes, blocked grains, mass factor kappa. The pair
// list is the JAX engine's (2, C) list (i < j, padded with N); it is rebuilt here with a cell
// list when a grain moved more than skin/2 since the last build (or every n_regen steps) and
// the pair history follows its pair key. A list that would exceed C pairs stops the run with
// the overflow flag set (the host re-allocates).
//
// Interface: the inputs, outputs (T = float or double, I = int32), packed scalar slots and
// attributes are declared once, by name, in interface.py, which writes engine_io.h (enums
// dj_io::IN_*, OUT_*, SC_*, IV_*, SO_*, IO_*, the field table checked by dispatch() and
// DJ_ATTRS); see there what each field holds.
//
// 2D scenes (attribute dim = 2; dem_jax/native/__init__.py lifts them): disks in the plane
// z = 0, every vector with z = 0 and the spin (0, 0, omega), so that each 3D expression
// below reduces to the JAX engine's 2D one operation for operation (a zero term added is
// exact: dot3 = the 2D dot, cross3(w, r) = omega (-r_y, r_x), the moment's z = r_x f_y -
// r_y f_x); the cell list has one layer in z. What differs in 2D is written out: the
// segment wall kind, and the in-plane perpendicular of an axisymmetric wall's axis.

#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#ifdef DJ_JVP
#include <immintrin.h>  // the dual numbers' tangent lanes (fused multiply-add)
#endif

#include "engine_io.h"  // the interface, generated from interface.py
#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

#ifdef DJ_PROF  // development: per-phase wall time of thread 0, printed at the end of a call
#include <cstdio>
#ifdef DJ_PROF_CPU  // (with -DDJ_PROF_CPU: thread 0's CPU time, steadier on a loaded machine)
#include <ctime>
static inline double dj_now() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return double(t.tv_sec) + 1e-9 * double(t.tv_nsec);
}
#else
static inline double dj_now() { return omp_get_wtime(); }
#endif
static double dj_prof[17];
#define DJ_TIC(v) double v = dj_now()
#define DJ_TOC(k, v) do { if (omp_get_thread_num() == 0) { double _t = dj_now(); dj_prof[k] += _t - v; v = _t; } } while (0)
#else
#define DJ_TIC(v)
#define DJ_TOC(k, v)
#endif

namespace {

// --- forward-mode sensitivities: a dual number (value + NT tangents) --------------------
// The kernel is templated on its float type; instantiated for Dual<double, NT> (build flag
// DJ_JVP, handler DemJaxNativeStepsJvp below) every real quantity carries d/dtheta for NT
// directions: arithmetic by the chain rule, comparisons (contact on/off, Coulomb cap, bridge
// rupture, list rebuilds) on the value only, as jax.jvp follows the branch taken. The value
// part runs the same operations as the float run (identical primal results).
// The NT tangents are the lanes of one GCC vector of L = 1, 2 or 4 doubles (NT = 3 padded
// to 4; the pad lane starts at 0 and is never read): each dual operation is the value's
// scalar operation plus one vector operation (one AVX2 instruction for L = 4), where a loop
// over NT scalar tangents compiled to NT scalar instructions. The vector is 8-byte aligned
// (a typedef may lower the alignment): a dual of NT = 3 or 4 is 40 bytes, not 64.
template <typename V, int L>
struct TanLanes {
  typedef V type __attribute__((vector_size(sizeof(V) * L), aligned(sizeof(V))));
};
// one tangent: a plain scalar (a 1-lane vector went through the stack and the integer
// registers: jvp with 1 tangent measured 8 % slower than with the scalar-array dual)
template <typename V>
struct TanLanes<V, 1> {
  typedef V type;
};
// lane k of the tangents, for the few element-wise uses (the buffers' copies, pow)
template <typename Tan>
inline auto tan_get(const Tan& t, int k) { return t[k]; }
inline double tan_get(const double& t, int) { return t; }
template <typename Tan, typename V>
inline void tan_set(Tan& t, int k, V x) { t[k] = x; }
inline void tan_set(double& t, int, double x) { t = x; }
constexpr int tan_lanes(int nt) { return nt <= 1 ? 1 : nt <= 2 ? 2 : 4; }
// c + a b and c - a b on the tangent lanes (a broadcast): one fused multiply-add where the
// CPU has one (the tangents only: the value keeps the plain kernel's unfused operations,
// -ffp-contract=off; a tangent then differs from the unfused one by rounding, ~1e-16)
template <typename Tan, typename V>
inline Tan tan_madd(Tan a, V b, Tan c) { return a * b + c; }
template <typename Tan, typename V>
inline Tan tan_nmadd(Tan a, V b, Tan c) { return c - a * b; }
#if defined(DJ_JVP) && defined(__FMA__)
using Tan2 = TanLanes<double, 2>::type;
using Tan4 = TanLanes<double, 4>::type;
inline double tan_madd(double a, double b, double c) { return __builtin_fma(a, b, c); }
inline Tan2 tan_madd(Tan2 a, double b, Tan2 c) { return _mm_fmadd_pd(a, _mm_set1_pd(b), c); }
inline Tan4 tan_madd(Tan4 a, double b, Tan4 c) { return _mm256_fmadd_pd(a, _mm256_set1_pd(b), c); }
inline double tan_nmadd(double a, double b, double c) { return __builtin_fma(-a, b, c); }
inline Tan2 tan_nmadd(Tan2 a, double b, Tan2 c) { return _mm_fnmadd_pd(a, _mm_set1_pd(b), c); }
inline Tan4 tan_nmadd(Tan4 a, double b, Tan4 c) { return _mm256_fnmadd_pd(a, _mm256_set1_pd(b), c); }
#endif

template <typename V, int NT>
struct Dual {
  static constexpr int L = tan_lanes(NT);
  using Tan = typename TanLanes<V, L>::type;
  V v;
  Tan d;
  Dual() = default;
  Dual(V x) : v(x), d(Tan{}) {}  // a constant (zero tangents)
  // copies member by member (value, then the tangent vector): as a 40-byte aggregate GCC
  // copied a dual through the stack in 16-byte pieces straddling the 8- and 32-byte stores
  // that had made it (a store-forwarding stall on every such copy: ~half of kick_block)
  Dual(const Dual& o) : v(o.v), d(o.d) {}
  Dual& operator=(const Dual& o) {
    v = o.v;
    d = o.d;
    return *this;
  }
  explicit operator V() const { return v; }
  explicit operator int() const { return int(v); }
  Dual& operator+=(const Dual& b) {
    v = v + b.v;
    d = d + b.d;
    return *this;
  }
  Dual& operator-=(const Dual& b) {
    v = v - b.v;
    d = d - b.d;
    return *this;
  }
  Dual& operator*=(const Dual& b) { return *this = *this * b; }
  Dual& operator/=(const Dual& b) { return *this = *this / b; }
  friend Dual operator-(const Dual& a) {
    Dual r;
    r.v = -a.v;
    r.d = -a.d;
    return r;
  }
  friend Dual operator+(const Dual& a, const Dual& b) {
    Dual r;
    r.v = a.v + b.v;
    r.d = a.d + b.d;
    return r;
  }
  friend Dual operator-(const Dual& a, const Dual& b) {
    Dual r;
    r.v = a.v - b.v;
    r.d = a.d - b.d;
    return r;
  }
  friend Dual operator*(const Dual& a, const Dual& b) {  // d(ab) = a' b + a b'
    Dual r;
    r.v = a.v * b.v;
    r.d = tan_madd(a.d, b.v, a.v * b.d);
    return r;
  }
  friend Dual operator/(const Dual& a, const Dual& b) {  // d(a/b) = (a' - (a/b) b') / b
    Dual r;
    r.v = a.v / b.v;
    r.d = tan_nmadd(b.d, r.v, a.d) / b.v;
    return r;
  }
  friend bool operator<(const Dual& a, const Dual& b) { return a.v < b.v; }
  friend bool operator>(const Dual& a, const Dual& b) { return a.v > b.v; }
  friend bool operator<=(const Dual& a, const Dual& b) { return a.v <= b.v; }
  friend bool operator>=(const Dual& a, const Dual& b) { return a.v >= b.v; }
  friend bool operator==(const Dual& a, const Dual& b) { return a.v == b.v; }
  friend bool operator!=(const Dual& a, const Dual& b) { return a.v != b.v; }
};

// f(a) with f'(a.v) = df: the tangents scaled by df
template <typename V, int NT>
inline Dual<V, NT> dual_chain(V f, V df, const Dual<V, NT>& a) {
  Dual<V, NT> r;
  r.v = f;
  r.d = df * a.d;
  return r;
}

// accumulator of the liquid sums (RAY): double for float and double, the dual type itself
template <typename T>
struct Wide { using type = double; };
template <typename V, int NT>
struct Wide<Dual<V, NT>> { using type = Dual<V, NT>; };

}  // namespace

// the math functions the kernel calls, for the dual type (std:: overloads: the kernel
// calls them qualified). sqrt, cbrt at 0: tangent 0 (the kernel only takes them where the
// value is used on a branch that excludes 0, as the JAX engine's safe forms do)
namespace std {
template <typename V, int NT>
inline Dual<V, NT> sqrt(const Dual<V, NT>& a) {
  const V r = std::sqrt(a.v);
  return dual_chain(r, r > V(0) ? V(0.5) / r : V(0), a);
}
template <typename V, int NT>
inline Dual<V, NT> cbrt(const Dual<V, NT>& a) {
  const V r = std::cbrt(a.v);
  return dual_chain(r, r != V(0) ? V(1) / (V(3) * (r * r)) : V(0), a);
}
template <typename V, int NT>
inline Dual<V, NT> exp(const Dual<V, NT>& a) {
  const V r = std::exp(a.v);
  return dual_chain(r, r, a);
}
template <typename V, int NT>
inline Dual<V, NT> log(const Dual<V, NT>& a) {
  return dual_chain(std::log(a.v), V(1) / a.v, a);
}
template <typename V, int NT>
inline Dual<V, NT> sin(const Dual<V, NT>& a) {
  return dual_chain(std::sin(a.v), std::cos(a.v), a);
}
template <typename V, int NT>
inline Dual<V, NT> cos(const Dual<V, NT>& a) {
  return dual_chain(std::cos(a.v), -std::sin(a.v), a);
}
template <typename V, int NT>
inline Dual<V, NT> abs(const Dual<V, NT>& a) {
  return dual_chain(std::abs(a.v), a.v > V(0) ? V(1) : (a.v < V(0) ? V(-1) : V(0)), a);
}
template <typename V, int NT>
inline Dual<V, NT> fabs(const Dual<V, NT>& a) {
  return std::abs(a);
}
// piecewise constant: zero tangents
template <typename V, int NT>
inline Dual<V, NT> nearbyint(const Dual<V, NT>& a) {
  return Dual<V, NT>(std::nearbyint(a.v));
}
template <typename V, int NT>
inline Dual<V, NT> floor(const Dual<V, NT>& a) {
  return Dual<V, NT>(std::floor(a.v));
}
template <typename V, int NT>
inline bool isfinite(const Dual<V, NT>& a) {
  return std::isfinite(a.v);
}
// fmod(a, b) = a - trunc(a/b) b
template <typename V, int NT>
inline Dual<V, NT> fmod(const Dual<V, NT>& a, const Dual<V, NT>& b) {
  Dual<V, NT> r;
  r.v = std::fmod(a.v, b.v);
  const V q = std::trunc(a.v / b.v);
  r.d = tan_nmadd(b.d, q, a.d);
  return r;
}
// a^b: d = b a^(b-1) a' + a^b log(a) b' (the second term only where b carries a tangent)
template <typename V, int NT>
inline Dual<V, NT> pow(const Dual<V, NT>& a, const Dual<V, NT>& b) {
  Dual<V, NT> r;
  r.v = std::pow(a.v, b.v);
  const V da = b.v * std::pow(a.v, b.v - V(1));
  for (int k = 0; k < Dual<V, NT>::L; ++k) {
    const V ak = tan_get(a.d, k), bk = tan_get(b.d, k);
    tan_set(r.d, k, da * ak + (bk != V(0) ? (r.v * std::log(a.v)) * bk : V(0)));
  }
  return r;
}
template <typename V, int NT>
struct numeric_limits<Dual<V, NT>> : numeric_limits<V> {
  static Dual<V, NT> quiet_NaN() { return Dual<V, NT>(numeric_limits<V>::quiet_NaN()); }
};
}  // namespace std

namespace {

template <typename T>
struct Scene {
  int N, C, W, S, dim;
  int normal, damping, tangential, n_regen, cohesion;
  bool per[3];
  T dt, g[3], kappa, lo[3], L[3], skin, r_list;
  const T *radius, *mass, *inertia, *pp, *wp, *wnormal, *cq;
  const int32_t *species, *blocked;
  // walls: kind (dj_io::WallKind), axisymmetric section, segment edge (their drivers: Driven)
  const int32_t* wkind;
  const T *wsize, *wedge;
  bool all_plane;
};

template <typename T>
inline void displacement(const Scene<T>& s, const T* a, const T* b, T* d) {
  for (int k = 0; k < 3; ++k) {
    d[k] = a[k] - b[k];
    if (s.per[k]) d[k] = d[k] - s.L[k] * std::nearbyint(d[k] / s.L[k]);
  }
}

template <typename T>
inline T dot3(const T* a, const T* b) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

template <typename T>
inline void cross3(const T* a, const T* b, T* c) {
  c[0] = a[1] * b[2] - a[2] * b[1];
  c[1] = a[2] * b[0] - a[0] * b[2];
  c[2] = a[0] * b[1] - a[1] * b[0];
}

// --- walls: geometry of the kinds (walls/primitives.py) and drivers (drivers.py) ---------

// Signed distance along one section coordinate to the nearer side of the slab [lo, hi]
// (walls/primitives.py _slab): q = max(lo - u, u - hi), sg the outward sign (-1 on the lo
// side). Bounds may be +-inf.
template <typename T>
inline void slab(T u, T lo, T hi, T& q, T& sg) {
  const bool below = (lo - u) > (u - hi);
  q = below ? lo - u : u - hi;
  sg = below ? T(-1) : T(1);
}

// A unit vector normal to the unit axis a (primitives.py _perpendicular): a x e_k, k the
// axis of the smallest |a_k| (the first one on ties), normalised.
template <typename T>
inline void perpendicular(const T* a, T* c, int dim = 3) {
  if (dim == 2) {  // in the plane: (-a_y, a_x) (primitives.py _perpendicular, 2D)
    c[0] = -a[1], c[1] = a[0], c[2] = T(0);
    return;
  }
  int k = 0;
  for (int m = 1; m < 3; ++m)
    if (std::abs(a[m]) < std::abs(a[k])) k = m;
  T e[3] = {T(0), T(0), T(0)};
  e[k] = T(1);
  cross3(a, e, c);
  const T nc = std::sqrt(dot3(c, c));
  for (int m = 0; m < 3; ++m) c[m] = c[m] / nc;
}

// Stage wall_contacts, geometry of grain (x, R) against wall wI of reference point wp
// (walls/primitives.py): returns D_n [m]; n the unit normal from the wall to the grain, dx
// the grain's image minus the wall point.
//   plane                 D_n = dx.n - R;
//   cylinder, shear_box   D_n = d(rho, z) - R, d the signed distance to the solid's
//                         meridian section size = (rho_min, rho_max, z_min, z_max) from its
//                         faces and edge (section_box), z = dx.a, rho = |dx - z a|;
//                         n = n_rho rho^ + n_z a.
//   segment (2D)          D_n = |x - q| - h - R, q the closest point of [a, b] (size = (h,
//                         owns_end, t_prev)): in the frame (u along t = e/|e| from a, v
//                         along the left normal) of the nearest image about the midpoint,
//                         the distance to the sheet [0, |e|] x [0, 0] (section_box); 1e6
//                         (walls.NO_CONTACT) where the closest feature is a neighbour's
//                         (the start on the previous segment's face, an end not owned).
template <typename T>
inline T segment_geometry(const Scene<T>& s, int wI, const T* x, T R, const T* wp, T* n,
                          T* dx) {
  const T* e = s.wedge + 3 * wI;
  const T Ls = std::sqrt(dot3(e, e));
  const T t[3] = {e[0] / Ls, e[1] / Ls, e[2] / Ls};
  const T nr[3] = {-t[1], t[0], T(0)};
  const T mid[3] = {wp[0] + T(0.5) * e[0], wp[1] + T(0.5) * e[1], wp[2] + T(0.5) * e[2]};
  T dxm[3];
  displacement(s, x, mid, dxm);
  const T u = dot3(dxm, t) + T(0.5) * Ls, v = dot3(dxm, nr);
  T qu, su, qv, sv, d, cu, cv;
  slab(u, T(0), Ls, qu, su);
  slab(v, T(0), T(0), qv, sv);
  if (qu > T(0) && qv > T(0)) {  // an end point
    d = std::sqrt(qu * qu + qv * qv);
    cu = (su * qu) / d;
    cv = (sv * qv) / d;
  } else if (qu >= qv) {
    d = qu, cu = su, cv = T(0);
  } else {  // the interior, either side
    d = qv, cu = T(0), cv = sv;
  }
  for (int k = 0; k < 3; ++k) {
    dx[k] = dxm[k] + T(0.5) * e[k];
    n[k] = cu * t[k] + cv * nr[k];
  }
  const T* sz = s.wsize + 4 * wI;
  const bool foreign_start = u <= T(0) && (dx[0] * sz[2] + dx[1] * sz[3]) < T(0);
  const bool foreign_end = u >= Ls && sz[1] <= T(0);
  return foreign_start || foreign_end ? T(1.0e6) : (d - sz[0]) - R;
}

template <typename T>
inline T wall_geometry(const Scene<T>& s, int wI, const T* x, T R, const T* wp, T* n, T* dx) {
  if (s.wkind[wI] == dj_io::WK_SEGMENT) return segment_geometry(s, wI, x, R, wp, n, dx);
  displacement(s, x, wp, dx);
  const T* a = s.wnormal + 3 * wI;
  if (s.wkind[wI] == dj_io::WK_PLANE) {
    for (int k = 0; k < 3; ++k) n[k] = a[k];
    return dot3(dx, a) - R;
  }
  const T z = dot3(dx, a);
  T r[3] = {dx[0] - z * a[0], dx[1] - z * a[1], dx[2] - z * a[2]}, rh[3];
  const T sq = dot3(r, r);
  const T rho = sq > T(0) ? std::sqrt(sq) : T(0);
  if (rho > T(0))
    for (int k = 0; k < 3; ++k) rh[k] = r[k] / rho;
  else
    perpendicular(a, rh, s.dim);
  const T* sz = s.wsize + 4 * wI;
  T qu, su, qv, sv, d, nu, nv;
  slab(rho, sz[0], sz[1], qu, su);
  slab(z, sz[2], sz[3], qv, sv);
  if (qu > T(0) && qv > T(0)) {  // the edge (a circular rim)
    d = std::sqrt(qu * qu + qv * qv);
    nu = (su * qu) / d;
    nv = (sv * qv) / d;
  } else if (qu >= qv) {  // face rho = const (ties: this one)
    d = qu, nu = su, nv = T(0);
  } else {  // face z = const
    d = qv, nu = T(0), nv = sv;
  }
  for (int k = 0; k < 3; ++k) n[k] = nu * rh[k] + nv * a[k];
  return d - R;
}

// n bodies moved by drivers per axis (dem_jax/drivers.py): the walls, or the clumps (rigid,
// translation only). drv (n, 3) the driver of each axis (dj_io::WallDriver), drive (n, 3, 3)
// its values, origin (n, 3) the reference points at t = 0, mass (n,) [kg]; any_force: some
// axis is 'force' or 'ramp'.
template <typename T>
struct Driven {
  int n;
  const int32_t* drv;
  const T *drive, *origin, *mass;
  bool any_force;
};

template <typename T>
Driven<T> driven(int n, const int32_t* drv, const T* drive, const T* origin, const T* mass) {
  bool f = false;
  for (int e = 0; e < 3 * n; ++e) f = f || drv[e] == dj_io::WD_FORCE || drv[e] == dj_io::WD_RAMP;
  return Driven<T>{n, drv, drive, origin, mass, f};
}

// Stage drift, the driven bodies' share (drivers.first_half): position at t_new = t + dt
// and the velocity used for this step's forces, per axis by its driver:
//   fixed      v = 0;                       velocity  x += v dt;
//   cyclic     (A, omega, phi): x = x0 + A (cos(omega t + phi) - cos phi),
//              v = -A omega sin(omega t + phi);
//   after      (v_a, t0): x = x0 + v_a (t - t0), v = v_a once t > t0, else x0, 0;
//   force, ramp  x += v dt + a dt^2/2, v += a dt/2 (a of the last bodies stage).
template <typename T>
void first_half(const Driven<T>& b, T dt, T* point, T* vel, const T* acc, T t_new) {
  for (int e = 0; e < 3 * b.n; ++e) {
    const T* d = b.drive + 3 * e;
    switch (b.drv[e]) {
      case dj_io::WD_FIXED:
        vel[e] = T(0);
        break;
      case dj_io::WD_VELOCITY:
        point[e] = point[e] + vel[e] * dt;
        break;
      case dj_io::WD_CYCLIC: {
        const T arg = d[1] * t_new + d[2];
        point[e] = b.origin[e] + d[0] * (std::cos(arg) - std::cos(d[2]));
        vel[e] = (-d[0] * d[1]) * std::sin(arg);
        break;
      }
      case dj_io::WD_AFTER: {
        const bool on = t_new > d[1];
        point[e] = b.origin[e] + (on ? d[0] * (t_new - d[1]) : T(0));
        vel[e] = on ? d[0] : T(0);
        break;
      }
      default: {  // force, ramp
        const T ha = T(0.5) * acc[e];
        point[e] = (point[e] + vel[e] * dt) + (ha * dt) * dt;
        vel[e] = vel[e] + ha * dt;
      }
    }
  }
}

// Stage bodies (drivers.second_half): force-driven axes get a = (F(t) + reaction)/m + g
// and v(t+dt) = v(t+dt/2) + a dt/2, F = F0 ('force') or min(R t, F_max) ('ramp'), reaction
// the grains' load on the body [N]; the other axes a = 0. Nothing without a force axis.
template <typename T>
void second_half(const Driven<T>& b, const T* g, T dt, const T* reaction, T* vel, T* acc,
                 T t_new) {
  if (!b.any_force) return;
  for (int e = 0; e < 3 * b.n; ++e) {
    const int drv = b.drv[e];
    if (drv != dj_io::WD_FORCE && drv != dj_io::WD_RAMP) {
      acc[e] = T(0);
      continue;
    }
    const T* d = b.drive + 3 * e;
    const T F = drv == dj_io::WD_FORCE ? d[0] : std::min(d[0] * t_new, d[1]);
    const T ae = (F + reaction[e]) / b.mass[e / 3] + g[e % 3];
    acc[e] = ae;
    vel[e] = vel[e] + (T(0.5) * ae) * dt;
  }
}

// One contact (pair or wall) in the fixed evaluation order of laws/model.py. Inputs: D_n,
// unit normal n (towards i), v_rel (contact point of i minus that of j), m_eff, R_eff,
// parameters q = [K_n | E*, alpha_n, mu, K_t], history xi (3), a_n = (a_i - a_j).n of the
// previous step (the dashpot's velocity predictor). Outputs F_n, the new history
// xi_new (zero when apart) and the tangential force Ft on i.
template <typename T, int NORMAL, int DAMP, int TANG>
__attribute__((always_inline)) inline void contact(T D_n, const T* n, const T* v_rel, T m_eff,
                                                   T R_eff, const T* q, const T* xi, T* xi_new,
                                                   T& F_n, T* Ft, T dt, T a_n,
                                                   T F_coh = T(0)) {
  const bool on = D_n < T(0);
  T F_el, K_eff;
  if (NORMAL == 0) {
    F_el = on ? -q[0] * D_n : T(0);
    K_eff = q[0];
  } else {
    T delta = on ? -D_n : T(0);
    T root = std::sqrt(on ? R_eff * delta : T(1));
    F_el = on ? (T(4) / T(3)) * q[0] * root * delta : T(0);
    K_eff = on ? T(2) * q[0] * root : T(0);
  }
  const T v_n = dot3(v_rel, n);
  T F_rep = F_el;
  if (DAMP) {
    T nu = q[1] * T(2) * std::sqrt(on ? m_eff * K_eff : T(1));
    // laws/damping.py viscous: end-of-step velocity; edge_weight over the first two steps
    // (and, attractive, the last two): g = s^q w = g1 s on [0, 1), G(s + 1/2) + k (s - 1)
    // on [1, 2), G(x) = x^(1+q)/(1+q), g1 = G(3/2), k = 2^q - G(5/2), q = 0 | 1/4
    const T v_end = v_n + T(0.5) * dt * (a_n - dt * K_eff * v_n / (on ? m_eff : T(1)));
    const T v_d = v_n < T(0) ? v_n : (DAMP == 2 ? v_n + dt * a_n : T(0));
    const T travel = std::abs(v_d) * dt;
    const bool edge = on && -D_n < T(2) * travel;
    const T sh = edge ? -D_n / (edge ? travel : T(1)) : T(2);
    const T h = sh + T(0.5);
    T wgt;
    if (NORMAL == 0) {
      wgt = sh < T(1) ? T(1.5) * sh : (sh < T(2) ? h - T(1.5) * (sh - T(1)) : T(1));
    } else {
      const T r = std::sqrt(std::sqrt(sh));
      const T g1 = T(1.3280183036403859), k = T(-1.32565974436315);
      const T g_hi = h * std::sqrt(std::sqrt(h)) / T(1.25) + k * (sh - T(1));
      wgt = sh < T(1) ? g1 * sh / r : (sh < T(2) ? g_hi / r : T(1));
    }
    wgt = edge ? wgt : T(1);
    F_rep = F_el + (on ? -nu * wgt * v_end : T(0));
    if (DAMP == 1) F_rep = std::max(F_rep, T(0));
  }
  F_n = F_rep + F_coh;  // F_coh <= 0: the cohesive term (eq. 2.16)
  Ft[0] = Ft[1] = Ft[2] = T(0);
  if (TANG == 0) return;
  const T thr = q[2] * std::max(F_n - F_coh, T(0));
  T v_t[3];
  for (int k = 0; k < 3; ++k) v_t[k] = v_rel[k] - v_n * n[k];
  if (TANG == 1) {  // regularized Coulomb (eq. 2.16)
    for (int k = 0; k < 3; ++k) Ft[k] = -q[3] * v_t[k];
    T f2 = dot3(Ft, Ft);
    T f = std::sqrt(f2);
    T scale = f > thr ? thr / (f > T(0) ? f : T(1)) : T(1);
    scale = thr > T(0) ? scale : T(0);
    for (int k = 0; k < 3; ++k) Ft[k] = Ft[k] * scale;
    return;
  }
  // spring-slider with history (laws/friction.py spring_slider)
  T xn = dot3(xi, n);
  T xt[3];
  for (int k = 0; k < 3; ++k) xt[k] = xi[k] - xn * n[k];
  T old_ = std::sqrt(dot3(xi, xi)), new_ = std::sqrt(dot3(xt, xt));
  T ratio = new_ > T(0) ? old_ / (new_ > T(0) ? new_ : T(1)) : T(1);
  for (int k = 0; k < 3; ++k) xt[k] = xt[k] * ratio + v_t[k] * dt;
  for (int k = 0; k < 3; ++k) Ft[k] = -q[3] * xt[k];
  T ft = std::sqrt(dot3(Ft, Ft));
  T scale = ft > thr ? thr / (ft > T(0) ? ft : T(1)) : T(1);
  for (int k = 0; k < 3; ++k) {
    Ft[k] = on ? Ft[k] * scale : T(0);
    xi_new[k] = on ? xt[k] * scale : T(0);
  }
}

#ifndef DJ_JVP
constexpr int TILE = 512;  // pairs per tile: the kernel's outputs stay in L1/L2
#else
constexpr int TILE = 128;  // (the dual build: 5x larger numbers; the same results)
#endif
constexpr int LD = TILE + 8;  // column stride (not a power of two: no cache-set conflicts)
// per-grain record read by the pair loops, one 64-byte line in float32:
// [x(3), R, v(t+dt/2)(3), kappa m, w(t+dt/2)(3), species, a(t)(3), -]
constexpr int GS = 16;

// Where the pair kernel reads its inputs: candidate pairs cand[k] (list positions), their
// grains rowof[pk] < jj[pk], the grain records G, the pair state (history xi (3), cohesion
// bd (2)), the parameter tables pp (S, S, 4) and cq (S, S, 4), and the minimum image
// d - Lm nearbyint(d / Ld) (Lm = 0, Ld = 1 on free axes).
template <typename T>
struct PairSrc {
  const int32_t *cand, *rowof, *jj;
  const T *G, *xi, *bd, *pp, *cq;
  const T* wt;  // capillary_liquid bridge weight (per pair)
  T* cc;        // per pair: the capillary bridge's constants (NC_CAP), see cohesion()
  int S;
  T Lm[3], Ld[3];
};
enum { O_F = 0, O_TI = 3, O_TJ = 6, O_FN = 9, O_XI = 10, O_OV = 13, O_BD, O_V, N_OUT = 16 };
enum { COH_NONE = 0, COH_UNIFORM, COH_AFFINE, COH_CAPILLARY, COH_LIQUID };

// Cohesion status with hysteresis (laws/cohesion.py _status): forms at D_n <= D_form,
// breaks at D_n > D_rupt.
template <typename T>
inline T coh_status(T D_n, T D_form, T D_rupt, T bonded) {
  return D_n <= D_form ? T(1) : (D_n > D_rupt ? T(0) : bonded);
}

// Cohesive term F_coh <= 0 [N] of one pair and its new state (bonded, V), in the JAX
// engine's expression order (laws/cohesion.py, laws/model.py):
//   uniform (eq. 2.4)   c = [f0, D_form, D_rupt]: F = -f0 while bonded;
//   affine (eq. 2.7)    c = [f0, D_form, D_rupt]: F = -f0 clip(1 - max(D_n, 0)/D_rupt, 0, 1);
//   capillary (eqs. 2.9-2.11, Soulie et al. 2006, bridge volume V_b at formation)
//     c = [theta, gamma_L, D_form, V_b]: F = -pi gamma sqrt(R1 R2) (exp(A D/R2 + B) + C),
//     R2 the larger radius, D = max(D_n, 0), rupture at D_n > (1 + theta/2) V^(1/3);
//   capillary_liquid (the same with V from a liquid model) c = [theta, gamma_L, D_form, -]:
//     F times the bridge weight wgt; V is kept at rupture (the liquid exchange moves it).
// The capillary laws cache per pair cc = [V*, D_rupt, A, B, C, -pi gamma sqrt(R1 R2)], the
// bridge's constants for the volume V* they were computed with (NaN: none): while the volume
// and the pair are unchanged a step costs one exp instead of log, pow, cbrt, sqrt and exp, in
// the same expressions (identical results).
constexpr int NC_CAP = 6;
// the constants cc of a bridge of volume Vb between radii rs <= rl (eqs. 2.10-2.11)
template <typename T>
inline void cap_constants(T Vb, T rs, T rl, T theta, T gam, T* __restrict cc) {
  const bool wet = Vb > T(0);
  const T vs = (wet ? Vb : T(1)) / ((rl * rl) * rl);
  const T ln_v = std::log(vs);
  cc[0] = Vb;
  cc[1] = wet ? (T(1) + T(0.5) * theta) * std::cbrt(wet ? Vb : T(1)) : T(0);
  cc[2] = T(-1.1) * std::pow(vs, T(-0.53));
  cc[3] = ((T(-0.148) * ln_v + T(-0.96)) * (theta * theta) + T(-0.0082) * ln_v) + T(0.48);
  cc[4] = T(0.0018) * ln_v + T(0.078);
  cc[5] = (T(-M_PI) * gam) * std::sqrt(rs * rl);
}

// exp(x) in a form the compiler vectorises (the capillary loop below): x = n ln2 + r,
// |r| <= ln2/2 (Cody-Waite split of ln2), exp(r) by its Taylor polynomial (degree 7 in
// float32: remainder 5e-9; degree 13 in float64: 4e-18), times 2^n built in the exponent
// bits; x clamped to the normal range (exp(-87) ~ 1.6e-38 for anything below: the
// bridge force is cc5 (exp + cc4), cc4 ~ 0.07). Within an ulp or two of libm's exp.
// The dual numbers: the same value (the primal of a dual run stays the float run's),
// tangent exp(x) x'.
template <typename T>
inline T vexp(T x) {
  return std::exp(x);
}
template <>
inline float vexp<float>(float x) {
  x = std::min(std::max(x, -87.0f), 88.0f);
  const float n = std::nearbyint(x * 1.44269504088896341f);
  const float r = (x - n * 0.693359375f) - n * -2.12194440e-4f;
  float p = 1.0f / 5040.0f;
  p = p * r + 1.0f / 720.0f;
  p = p * r + 1.0f / 120.0f;
  p = p * r + 1.0f / 24.0f;
  p = p * r + 1.0f / 6.0f;
  p = p * r + 0.5f;
  p = p * r + 1.0f;
  p = p * r + 1.0f;
  const int32_t e = (int32_t(n) + 127) << 23;
  float sc;
  std::memcpy(&sc, &e, sizeof sc);
  return p * sc;
}
template <>
inline double vexp<double>(double x) {
  x = std::min(std::max(x, -708.0), 709.0);
  const double n = std::nearbyint(x * 1.4426950408889634074);
  const double r = (x - n * 6.93147180369123816490e-01) - n * 1.90821492927058770002e-10;
  const double inv[14] = {1.0, 1.0, 1.0 / 2, 1.0 / 6, 1.0 / 24, 1.0 / 120, 1.0 / 720,
                          1.0 / 5040, 1.0 / 40320, 1.0 / 362880, 1.0 / 3628800,
                          1.0 / 39916800, 1.0 / 479001600, 1.0 / 6227020800.0};
  double p = inv[13];
  for (int m = 12; m >= 0; --m) p = p * r + inv[m];
  const int64_t e = (int64_t(n) + 1023) << 52;
  double sc;
  std::memcpy(&sc, &e, sizeof sc);
  return p * sc;
}

template <typename V, int NT>
inline Dual<V, NT> vexp(const Dual<V, NT>& x) {
  const V r = vexp<V>(x.v);
  return dual_chain(r, r, x);
}

template <typename T>
inline T cohesion(int law, T D_n, T Ri, T Rj, const T* c, T& bonded, T& V, T wgt,
                  T* __restrict cc) {
  if (law == COH_UNIFORM) {
    bonded = coh_status(D_n, c[1], c[2], bonded);
    return bonded > T(0) ? -c[0] : T(0);
  }
  if (law == COH_AFFINE) {
    const T D_rupt = c[2];
    bonded = coh_status(D_n, c[1], D_rupt, bonded);
    const bool pos = D_rupt > T(0);
    const T frac = std::max(D_n, T(0)) / (pos ? D_rupt : T(1));
    const T F = -c[0] * std::min(std::max(T(1) - frac, T(0)), T(1));
    return bonded > T(0) ? (pos ? F : -c[0]) : T(0);
  }
  const T theta = c[0], gam = c[1];
  const bool liq = law == COH_LIQUID;
  const T Vb = V > T(0) || liq ? V : c[3];
  const bool wet = Vb > T(0);
  const T rs = std::min(Ri, Rj), rl = std::max(Ri, Rj);
  if (!(cc[0] == Vb)) cap_constants(Vb, rs, rl, theta, gam, cc);  // for this volume
  bonded = coh_status(D_n, c[2], cc[1], bonded);
  const T gap = D_n > T(0) ? D_n : T(0);
  T F = T(0);
  if (wet && bonded > T(0)) F = cc[5] * (std::exp((cc[2] * gap) / rl + cc[3]) + cc[4]);
  if (liq) return F * wgt;
  V = bonded > T(0) ? Vb : T(0);
  return F;
}

// Stage pair_geometry of one pair (laws/geometry.py): the minimum image dr of x_i - x_j
// (d - Lm nearbyint(d / Ld)), the normal distance D_n = |dr| - R_i - R_j [m] (returned) and
// the unit normal nn = dr / |dr| (towards i), from the grain records G at offsets oi, oj.
template <typename T>
__attribute__((always_inline)) inline T pair_geometry(const T* __restrict G, int oi, int oj,
                                                      T L0, T L1, T L2, T D0, T D1, T D2,
                                                      T* nn) {
  T dr[3] = {G[oi + 0] - G[oj + 0], G[oi + 1] - G[oj + 1], G[oi + 2] - G[oj + 2]};
  dr[0] = dr[0] - L0 * std::nearbyint(dr[0] / D0);
  dr[1] = dr[1] - L1 * std::nearbyint(dr[1] / D1);
  dr[2] = dr[2] - L2 * std::nearbyint(dr[2] / D2);
  const T dist2 = dot3(dr, dr);
  const T Ri = G[oi + 3], Rj = G[oj + 3];
  const bool nz = dist2 > T(0);
  const T dist = std::sqrt(nz ? dist2 : T(1));
  for (int c = 0; c < 3; ++c) nn[c] = dr[c] / dist;
  return nz ? (dist - Ri) - Rj : T(1);
}

// Forces of n <= TILE candidate pairs src.cand[k], read from the grain records and the pair
// state (gathers, no branches: the compiler vectorises it; the cohesive variants evaluate
// the cohesion law first in a scalar loop). out[c * LD + k]: force on i (3), moment on i (3), on j (3), F_n, new history (3),
// overlap / min radius, cohesion state (2).
template <typename T, int NORMAL, int DAMP, int TANG, bool COH>
void pair_kernel(int n, const PairSrc<T>& src, T* __restrict out, T dt, int coh) {
  const int32_t* __restrict cand = src.cand;
  const int32_t* __restrict rowof = src.rowof;
  const int32_t* __restrict jj = src.jj;
  const T* __restrict G = src.G;
  const T* __restrict xi = src.xi;
  const T* __restrict bd = src.bd;
  const T* __restrict pp = src.pp;
  const T* __restrict cq = src.cq;
  const int S = src.S;
  const T L0 = src.Lm[0], L1 = src.Lm[1], L2 = src.Lm[2];
  const T D0 = src.Ld[0], D1 = src.Ld[1], D2 = src.Ld[2];
  // cohesion first, in a scalar loop of its own (status, F_coh, new state per pair), so that
  // the contact loop below stays branch-free and vectorised as in the dry kernels
  alignas(64) T fco[TILE];
  if (COH && coh >= COH_CAPILLARY) {
    // the capillary laws, the expressions of cohesion() in three passes so that the
    // compiler vectorises the costly ones: (1) D_n from the grain records (gathers), (2) per
    // pair, scalar: the bridge's constants refreshed where its volume changed (rare: after a
    // rebuild or a redistribution), the bond status, the exponent, (3) the forces (vexp)
    const bool liq = coh == COH_LIQUID;
    alignas(64) T dn_[TILE], rl_[TILE], ar_[TILE], c4_[TILE], c5_[TILE], on_[TILE], w_[TILE];
    for (int k = 0; k < n; ++k) {
      const int pk = cand[k], i = rowof[pk], j = jj[pk];
      const int oi = GS * i, oj = GS * j;
      T dr[3] = {G[oi + 0] - G[oj + 0], G[oi + 1] - G[oj + 1], G[oi + 2] - G[oj + 2]};
      dr[0] = dr[0] - L0 * std::nearbyint(dr[0] / D0);
      dr[1] = dr[1] - L1 * std::nearbyint(dr[1] / D1);
      dr[2] = dr[2] - L2 * std::nearbyint(dr[2] / D2);
      const T dist2 = dot3(dr, dr);
      const T Ri = G[oi + 3], Rj = G[oj + 3];
      const bool nz = dist2 > T(0);
      const T dist = std::sqrt(nz ? dist2 : T(1));
      dn_[k] = nz ? (dist - Ri) - Rj : T(1);
      rl_[k] = std::max(Ri, Rj);
    }
    const T* __restrict wt = src.wt;
    T* __restrict cc = src.cc;
    for (int k = 0; k < n; ++k) {
      const int pk = cand[k], i = rowof[pk], j = jj[pk];
      const int ps = int(G[GS * i + 11]) * S + int(G[GS * j + 11]);
      const T V = bd[2 * pk + 1];
      const T Vb = V > T(0) || liq ? V : cq[4 * ps + 3];
      T* __restrict c_ = cc + NC_CAP * size_t(pk);
      if (!(c_[0] == Vb)) {
        const T Ri = G[GS * i + 3], Rj = G[GS * j + 3];
        cap_constants(Vb, std::min(Ri, Rj), std::max(Ri, Rj), cq[4 * ps], cq[4 * ps + 1], c_);
      }
      const T D_n = dn_[k];
      const T bonded = coh_status(D_n, cq[4 * ps + 2], c_[1], bd[2 * pk]);
      const T gap = D_n > T(0) ? D_n : T(0);
      ar_[k] = (c_[2] * gap) / rl_[k] + c_[3];
      c4_[k] = c_[4];
      c5_[k] = c_[5];
      on_[k] = Vb > T(0) && bonded > T(0) ? T(1) : T(0);
      w_[k] = wt[pk];
      out[O_BD * LD + k] = bonded;
      out[O_V * LD + k] = liq ? V : (bonded > T(0) ? Vb : T(0));
    }
    for (int k = 0; k < n; ++k) {
      const T F0 = c5_[k] * (vexp(ar_[k]) + c4_[k]);
      const T F = on_[k] > T(0) ? F0 : T(0);
      fco[k] = liq ? F * w_[k] : F;
    }
  } else if (COH)
    for (int k = 0; k < n; ++k) {
      const int pk = cand[k], i = rowof[pk], j = jj[pk];
      T nn_[3];
      const T D_n = pair_geometry(G, GS * i, GS * j, L0, L1, L2, D0, D1, D2, nn_);
      const int ps = int(G[GS * i + 11]) * S + int(G[GS * j + 11]);
      const T c[4] = {cq[4 * ps], cq[4 * ps + 1], cq[4 * ps + 2], cq[4 * ps + 3]};
      T bonded = bd[2 * pk], V = bd[2 * pk + 1];
      fco[k] = cohesion(coh, D_n, G[GS * i + 3], G[GS * j + 3], c, bonded, V, src.wt[pk],
                        src.cc + (coh >= COH_CAPILLARY ? NC_CAP * size_t(pk) : 0));
      out[O_BD * LD + k] = bonded;
      out[O_V * LD + k] = V;
    }
  for (int k = 0; k < n; ++k) {
    const int pk = cand[k], i = rowof[pk], j = jj[pk];
    const int oi = GS * i, oj = GS * j;  // (int offsets: the loads become gathers)
    // pair_geometry, written out (calling it here measured ~1.6x slower at N = 16 000)
    T dr[3] = {G[oi + 0] - G[oj + 0], G[oi + 1] - G[oj + 1], G[oi + 2] - G[oj + 2]};
    dr[0] = dr[0] - L0 * std::nearbyint(dr[0] / D0);
    dr[1] = dr[1] - L1 * std::nearbyint(dr[1] / D1);
    dr[2] = dr[2] - L2 * std::nearbyint(dr[2] / D2);
    const T dist2 = dot3(dr, dr);
    const T Ri = G[oi + 3], Rj = G[oj + 3];
    const bool nz = dist2 > T(0);
    const T dist = std::sqrt(nz ? dist2 : T(1));
    const T D_n = nz ? (dist - Ri) - Rj : T(1);
    T nn[3] = {dr[0] / dist, dr[1] / dist, dr[2] / dist};
    T rn_i[3] = {-Ri * nn[0], -Ri * nn[1], -Ri * nn[2]}, rn_j[3] = {Rj * nn[0], Rj * nn[1], Rj * nn[2]};
    const T wi[3] = {G[oi + 8], G[oi + 9], G[oi + 10]};
    const T wj[3] = {G[oj + 8], G[oj + 9], G[oj + 10]};
    T ci[3], cj[3];
    cross3(wi, rn_i, ci);
    cross3(wj, rn_j, cj);
    T v_rel[3];
    for (int c = 0; c < 3; ++c) v_rel[c] = (G[oi + 4 + c] + ci[c]) - (G[oj + 4 + c] + cj[c]);
    const T mi = G[oi + 7], mj = G[oj + 7];
    const T m_eff = mi * mj / (mi + mj), R_eff = Ri * Rj / (Ri + Rj);
    const int ps = int(G[oi + 11]) * S + int(G[oj + 11]);  // species pair
    const T q[4] = {pp[4 * ps], pp[4 * ps + 1], pp[4 * ps + 2], pp[4 * ps + 3]};
    T a_n = T(0);  // the dashpot's velocity predictor
    if (DAMP)
      for (int c = 0; c < 3; ++c) a_n += (G[oi + 12 + c] - G[oj + 12 + c]) * nn[c];
    const T xo[3] = {TANG == 2 ? xi[3 * pk] : T(0), TANG == 2 ? xi[3 * pk + 1] : T(0),
                     TANG == 2 ? xi[3 * pk + 2] : T(0)};
    T xnew[3] = {T(0), T(0), T(0)}, F_n, Ft[3], F_coh = T(0);
    if (COH) F_coh = fco[k];
    contact<T, NORMAL, DAMP, TANG>(D_n, nn, v_rel, m_eff, R_eff, q, xo, xnew, F_n, Ft, dt,
                                   a_n, F_coh);
    T mFt[3] = {-Ft[0], -Ft[1], -Ft[2]}, ti[3], tj[3];
    cross3(rn_i, Ft, ti);
    cross3(rn_j, mFt, tj);
    for (int c = 0; c < 3; ++c) {
      out[(O_F + c) * LD + k] = F_n * nn[c] + Ft[c];
      out[(O_TI + c) * LD + k] = ti[c];
      out[(O_TJ + c) * LD + k] = tj[c];
      out[(O_XI + c) * LD + k] = xnew[c];
    }
    out[O_FN * LD + k] = F_n;
    out[O_OV * LD + k] = D_n < T(0) ? -D_n / std::min(Ri, Rj) : T(0);  // overlap / min radius
  }
}

template <typename T>
using PairKernel = void (*)(int, const PairSrc<T>&, T*, T, int);

// one instantiation per law combination; the cohesive ones (COH: scalar, libm calls) pick
// the cohesion law at run time
template <typename T, int NORMAL, int DAMP, bool COH>
PairKernel<T> pick4(int tang) {
  return tang == 0 ? pair_kernel<T, NORMAL, DAMP, 0, COH>
                   : tang == 1 ? pair_kernel<T, NORMAL, DAMP, 1, COH>
                               : pair_kernel<T, NORMAL, DAMP, 2, COH>;
}

template <typename T, int NORMAL, int DAMP>
PairKernel<T> pick3(int tang, bool coh) {
  return coh ? pick4<T, NORMAL, DAMP, true>(tang) : pick4<T, NORMAL, DAMP, false>(tang);
}

template <typename T, int NORMAL>
PairKernel<T> pick2(int damp, int tang, bool coh) {
  return damp == 0 ? pick3<T, NORMAL, 0>(tang, coh)
                   : damp == 1 ? pick3<T, NORMAL, 1>(tang, coh) : pick3<T, NORMAL, 2>(tang, coh);
}

template <typename T>
PairKernel<T> pick(int normal, int damp, int tang, bool coh) {
  return normal == 0 ? pick2<T, 0>(damp, tang, coh) : pick2<T, 1>(damp, tang, coh);
}

// The same contact for a grain-wall pair (scalar; laws chosen at run time).
template <typename T>
inline void wall_contact(const Scene<T>& s, T D_n, const T* n, const T* v_rel, T m_eff, T R_eff,
                         const T* q, T* xi, T& F_n, T* Ft, T dt, T a_n) {
  T xnew[3] = {0, 0, 0};
#define DJ_CASE(NO, DA, TA)                                                           \
  if (s.normal == NO && s.damping == DA && s.tangential == TA)                        \
    contact<T, NO, DA, TA>(D_n, n, v_rel, m_eff, R_eff, q, xi, xnew, F_n, Ft, dt, a_n);
#define DJ_T(NO, DA) DJ_CASE(NO, DA, 0) DJ_CASE(NO, DA, 1) DJ_CASE(NO, DA, 2)
#define DJ_D(NO) DJ_T(NO, 0) DJ_T(NO, 1) DJ_T(NO, 2)
  DJ_D(0) DJ_D(1)
#undef DJ_D
#undef DJ_T
#undef DJ_CASE
  if (s.tangential == 2)
    for (int k = 0; k < 3; ++k) xi[k] = xnew[k];
}

// Kick of a block of nb grains to v(t+dt), w(t+dt) (eqs. 2.33-2.37) from the summed forces
// and moments acc (stride FS); returns 1 if a position or velocity is not finite (x - x == 0
// fails only for inf and NaN). Free functions with restrict arguments: the compiler
// vectorises them (inside the OpenMP region it did not).
constexpr int FS = 8;  // per-grain slot of the force sums: [F(3), T(3), -, -]

template <typename T>
__attribute__((noinline)) int kick_block(int nb, const T* __restrict acc, const T* __restrict ms,
                                         const T* __restrict in_, const int32_t* __restrict bl,
                                         bool tq, T g0, T g1, T g2, T kap, const T* __restrict X,
                                         const T* __restrict VH, const T* __restrict WH,
                                         T* __restrict A, T* __restrict DW, T* __restrict V,
                                         T* __restrict Wv, T dt) {
  int nf = 0;
  for (int q = 0; q < nb; ++q) {
    const bool fr = !bl[q], ft = fr && tq;
    const T mq = ms[q], mi = kap * mq, kI = kap * in_[q];
    const T* F = acc + FS * q;
    const T a0 = fr ? (F[0] + mq * g0) / mi : T(0);
    const T a1 = fr ? (F[1] + mq * g1) / mi : T(0);
    const T a2 = fr ? (F[2] + mq * g2) / mi : T(0);
    const T e0 = ft ? F[3] / kI : T(0), e1 = ft ? F[4] / kI : T(0), e2 = ft ? F[5] / kI : T(0);
    A[3 * q] = a0, A[3 * q + 1] = a1, A[3 * q + 2] = a2;
    DW[3 * q] = e0, DW[3 * q + 1] = e1, DW[3 * q + 2] = e2;
    const T v0 = VH[3 * q] + (T(0.5) * a0) * dt, v1 = VH[3 * q + 1] + (T(0.5) * a1) * dt,
            v2 = VH[3 * q + 2] + (T(0.5) * a2) * dt;
    V[3 * q] = v0, V[3 * q + 1] = v1, V[3 * q + 2] = v2;
    Wv[3 * q] = WH[3 * q] + (T(0.5) * e0) * dt;
    Wv[3 * q + 1] = WH[3 * q + 1] + (T(0.5) * e1) * dt;
    Wv[3 * q + 2] = WH[3 * q + 2] + (T(0.5) * e2) * dt;
    const T z = ((X[3 * q] - X[3 * q]) + (X[3 * q + 1] - X[3 * q + 1])) +
                ((X[3 * q + 2] - X[3 * q + 2]) + ((v0 - v0) + ((v1 - v1) + (v2 - v2))));
    nf |= !(z == T(0));
  }
  return nf;
}

// Drift of n3 = 3 nb coordinates to x(t+dt), v(t+dt/2), w(t+dt/2) (eqs. 2.30-2.32);
// XO: the squared step of each coordinate.
template <typename T>
__attribute__((noinline)) void drift_block(int n3, T* __restrict X, const T* __restrict V,
                                           const T* __restrict A, const T* __restrict Wv,
                                           const T* __restrict DW, T* __restrict VH,
                                           T* __restrict WH, T* __restrict XO, T dt) {
  for (int e = 0; e < n3; ++e) {
    const T xo = X[e], ak = T(0.5) * A[e];
    const T xn = (xo + V[e] * dt) + (ak * dt) * dt;
    VH[e] = V[e] + ak * dt;
    WH[e] = Wv[e] + (T(0.5) * DW[e]) * dt;
    X[e] = xn;
    XO[e] = (xn - xo) * (xn - xo);
  }
}

// Bit `bit` of fb[q] set for the grains of a block closer to plane wall (n, c) than 1e-3
// of their radius (or touching it): a vectorised test with a margin over the exact one.
template <typename T>
__attribute__((noinline)) void wall_flags(int nb, const T* __restrict X, const T* __restrict R,
                                          T n0, T n1, T n2, T c0, T c1, T c2, T pm0, T pm1,
                                          T pm2, T iL0, T iL1, T iL2, int bit,
                                          uint32_t* __restrict fb) {
  for (int q = 0; q < nb; ++q) {
    T d0 = X[3 * q] - c0, d1 = X[3 * q + 1] - c1, d2 = X[3 * q + 2] - c2;
    d0 = d0 - pm0 * std::nearbyint(d0 * iL0);
    d1 = d1 - pm1 * std::nearbyint(d1 * iL1);
    d2 = d2 - pm2 * std::nearbyint(d2 * iL2);
    const bool near = ((d0 * n0 + d1 * n1) + d2 * n2) - R[q] < T(1e-3) * R[q];
    fb[q] |= uint32_t(near) << bit;
  }
}

// The same for an axisymmetric wall (cylinder, shear-box half) of point c, unit axis a and
// meridian section sz = (rho_min, rho_max, z_min, z_max): the distance d(rho, z) of
// wall_geometry() is at least max(q_rho, q_z), the distances to the two slabs (equal to it
// off the edge), so max(q_rho, q_z) - R < 1e-3 R flags a superset of the grains the exact
// test d - R < 1e-3 R flags (branch-free: vectorised; the exact law decides contact).
template <typename T>
__attribute__((noinline)) void axi_wall_flags(int nb, const T* __restrict X,
                                              const T* __restrict R, T a0, T a1, T a2, T c0,
                                              T c1, T c2, T pm0, T pm1, T pm2, T iL0, T iL1,
                                              T iL2, T rlo, T rhi, T zlo, T zhi, int bit,
                                              uint32_t* __restrict fb) {
  for (int q = 0; q < nb; ++q) {
    T d0 = X[3 * q] - c0, d1 = X[3 * q + 1] - c1, d2 = X[3 * q + 2] - c2;
    d0 = d0 - pm0 * std::nearbyint(d0 * iL0);
    d1 = d1 - pm1 * std::nearbyint(d1 * iL1);
    d2 = d2 - pm2 * std::nearbyint(d2 * iL2);
    const T z = (d0 * a0 + d1 * a1) + d2 * a2;
    const T r0 = d0 - z * a0, r1 = d1 - z * a1, r2 = d2 - z * a2;
    const T rho = std::sqrt((r0 * r0 + r1 * r1) + r2 * r2);
    const T qu = std::max(rlo - rho, rho - rhi), qv = std::max(zlo - z, z - zhi);
    const bool near = std::max(qu, qv) - R[q] < T(1e-3) * R[q];
    fb[q] |= uint32_t(near) << bit;
  }
}

#ifdef DJ_JVP
// The dual build: the wall flags depend on the values only; the float kernel's vectorised
// test on a copy of them (the same flags; the dual records' 40-byte stride kept it scalar).
template <typename V, int NT>
void wall_flags(int nb, const Dual<V, NT>* X, const Dual<V, NT>* R, Dual<V, NT> n0,
                Dual<V, NT> n1, Dual<V, NT> n2, Dual<V, NT> c0, Dual<V, NT> c1, Dual<V, NT> c2,
                Dual<V, NT> pm0, Dual<V, NT> pm1, Dual<V, NT> pm2, Dual<V, NT> iL0,
                Dual<V, NT> iL1, Dual<V, NT> iL2, int bit, uint32_t* fb) {
  constexpr int B = 256;
  alignas(64) V x_[3 * B], r_[B];
  for (int q0 = 0; q0 < nb; q0 += B) {
    const int m = std::min(B, nb - q0);
    for (int e = 0; e < 3 * m; ++e) x_[e] = X[3 * q0 + e].v;
    for (int q = 0; q < m; ++q) r_[q] = R[q0 + q].v;
    wall_flags<V>(m, x_, r_, n0.v, n1.v, n2.v, c0.v, c1.v, c2.v, pm0.v, pm1.v, pm2.v, iL0.v,
                  iL1.v, iL2.v, bit, fb + q0);
  }
}
#endif

// x, v(t+dt/2), w(t+dt/2), a(t) of nb grains into their records (GS apart)
template <typename T>
__attribute__((noinline)) void pack_block(int nb, const T* __restrict X, const T* __restrict VH,
                                          const T* __restrict WH, const T* __restrict A,
                                          T* __restrict G) {
  for (int q = 0; q < nb; ++q) {
    T* g = G + GS * q;
    g[0] = X[3 * q], g[1] = X[3 * q + 1], g[2] = X[3 * q + 2];
    g[4] = VH[3 * q], g[5] = VH[3 * q + 1], g[6] = VH[3 * q + 2];
    g[8] = WH[3 * q], g[9] = WH[3 * q + 1], g[10] = WH[3 * q + 2];
    g[12] = A[3 * q], g[13] = A[3 * q + 1], g[14] = A[3 * q + 2];
  }
}

// Half list of the pairs closer than r_list, rows sorted by i (then by j). Returns false
// when more than C pairs are found.
template <typename T>
bool build_list(const Scene<T>& s, const T* x, std::vector<int32_t>& off,
                std::vector<int32_t>& jj) {
  const int N = s.N;
  T lo[3], ext[3], cs[3];
  int nc[3];
  for (int k = 0; k < 3; ++k) {
    T a = s.lo[k], b = s.lo[k] + s.L[k];
    if (!s.per[k]) {
      a = b = N ? x[k] : T(0);
      for (int i = 0; i < N; ++i) {
        a = std::min(a, x[3 * i + k]);
        b = std::max(b, x[3 * i + k]);
      }
    }
    lo[k] = a;
    ext[k] = std::max(b - a, s.r_list);
  }
  long long total;
  T side = s.r_list;
  for (;;) {  // cells of side >= r_list; coarser when a stray grain would make the grid huge
    total = 1;
    for (int k = 0; k < 3; ++k) {
      nc[k] = std::max(1, int(std::floor(ext[k] / side)));
      cs[k] = ext[k] / nc[k];
      total *= nc[k];
    }
    if (total <= 8LL * N + 64) break;
    side *= T(1.5);
  }
  std::vector<int32_t> cell(N), start(total + 1, 0), order(N);
  for (int i = 0; i < N; ++i) {
    int c[3];
    for (int k = 0; k < 3; ++k) {
      T u = (x[3 * i + k] - lo[k]) / cs[k];
      int ck = std::isfinite(u) ? int(std::floor(u)) : 0;
      if (s.per[k]) ck = ((ck % nc[k]) + nc[k]) % nc[k];
      c[k] = std::min(std::max(ck, 0), nc[k] - 1);
    }
    cell[i] = (c[0] * nc[1] + c[1]) * nc[2] + c[2];
    start[cell[i] + 1]++;
  }
  for (long long c = 0; c < total; ++c) start[c + 1] += start[c];
  {
    std::vector<int32_t> fill(start.begin(), start.end() - 1);
    for (int i = 0; i < N; ++i) order[fill[cell[i]]++] = i;
  }
  const T r2 = s.r_list * s.r_list;
  std::vector<std::vector<int32_t>> rows(N);
  std::vector<int32_t> nb;
  for (int i = 0; i < N; ++i) {
    int ci[3] = {int(cell[i] / (nc[1] * nc[2])), int((cell[i] / nc[2]) % nc[1]),
                 int(cell[i] % nc[2])};
    int cand[3][3], ncand[3];
    for (int k = 0; k < 3; ++k) {
      ncand[k] = 0;
      for (int o = -1; o <= 1; ++o) {
        int c = ci[k] + o;
        if (s.per[k]) c = ((c % nc[k]) + nc[k]) % nc[k];
        if (c < 0 || c >= nc[k]) continue;
        bool dup = false;
        for (int m = 0; m < ncand[k]; ++m) dup |= cand[k][m] == c;
        if (!dup) cand[k][ncand[k]++] = c;
      }
    }
    auto& row = rows[i];
    for (int a = 0; a < ncand[0]; ++a)
      for (int b = 0; b < ncand[1]; ++b)
        for (int e = 0; e < ncand[2]; ++e) {
          int c = (cand[0][a] * nc[1] + cand[1][b]) * nc[2] + cand[2][e];
          for (int m = start[c]; m < start[c + 1]; ++m) {
            int j = order[m];
            if (j <= i) continue;
            T d[3];
            displacement(s, x + 3 * i, x + 3 * j, d);
            if (dot3(d, d) < r2) row.push_back(j);
          }
        }
    std::sort(row.begin(), row.end());
  }
  off.assign(N + 1, 0);
  for (int i = 0; i < N; ++i) off[i + 1] = off[i] + int32_t(rows[i].size());
  if (off[N] > s.C) return false;
  jj.resize(off[N]);
  for (int i = 0; i < N; ++i) std::copy(rows[i].begin(), rows[i].end(), jj.begin() + off[i]);
  return true;
}

// The kernel's buffers by field: data and element count of each input, data of each
// output (the FFI buffers themselves, or the dual copies of run_dual)
struct Io {
  const void* in[dj_io::IN_COUNT];
  size_t n_in[dj_io::IN_COUNT];
  void* out[dj_io::OUT_COUNT];
};

Io ffi_io(ffi::RemainingArgs args, ffi::RemainingRets rets) {
  Io io;
  for (int k = 0; k < dj_io::IN_COUNT; ++k) {
    auto b = args.get<ffi::AnyBuffer>(k).value();
    io.in[k] = b.untyped_data();
    io.n_in[k] = b.element_count();
  }
  for (int k = 0; k < dj_io::OUT_COUNT; ++k)
    io.out[k] = rets.get<ffi::AnyBuffer>(k).value()->untyped_data();
  return io;
}

template <typename T>
ffi::Error run(const Io& bufs, const dj_io::Attrs& at) {
  const int64_t n_steps = at.n_steps, periodic = at.periodic, threads = at.threads;
  auto count = [&](int k) { return bufs.n_in[k]; };
  auto inT = [&](int k) { return reinterpret_cast<const T*>(bufs.in[k]); };
  auto inI = [&](int k) { return reinterpret_cast<const int32_t*>(bufs.in[k]); };
  auto outT = [&](int k) { return reinterpret_cast<T*>(bufs.out[k]); };
  auto outI = [&](int k) { return reinterpret_cast<int32_t*>(bufs.out[k]); };

  Scene<T> s;
  s.N = int(count(dj_io::IN_RADIUS));
  s.C = int(count(dj_io::IN_IDX) / 2);
  s.W = int(count(dj_io::IN_WALL_POINT) / 3);
  {
    size_t S2 = count(dj_io::IN_PAIR_TABLE) / 4;
    s.S = int(std::lround(std::sqrt(double(S2))));
  }
  s.normal = int(at.normal);
  s.damping = int(at.damping);
  s.tangential = int(at.tangential);
  s.n_regen = int(at.n_regen);
  s.cohesion = int(at.cohesion);
  const bool coh = s.cohesion != COH_NONE;
  // liquid model (dem_jax/liquid.py): 0 none, RAY, RES+, RES0; RAY's period (0: rebuilds)
  enum { LIQ_NONE = 0, LIQ_RAY, LIQ_RESP, LIQ_RES0 };
  const int liquid = int(at.liquid), liq_every = int(at.liquid_every);
  // pair state kept by pair key: the spring-slider history, the cohesion state
  const bool keep_xi = s.tangential == 2, keep = keep_xi || coh;
  for (int k = 0; k < 3; ++k) s.per[k] = (periodic >> k) & 1;
  const T* sc = inT(dj_io::IN_SCALARS);
  s.dt = sc[dj_io::SC_DT];
  for (int k = 0; k < 3; ++k) {
    s.g[k] = sc[dj_io::SC_G + k];
    s.lo[k] = sc[dj_io::SC_LO + k];
    s.L[k] = sc[dj_io::SC_L + k];
  }
  s.kappa = sc[dj_io::SC_KAPPA];
  s.skin = sc[dj_io::SC_SKIN];
  s.r_list = sc[dj_io::SC_R_LIST];
  s.radius = inT(dj_io::IN_RADIUS);
  s.mass = inT(dj_io::IN_MASS);
  s.inertia = inT(dj_io::IN_INERTIA);
  s.species = inI(dj_io::IN_SPECIES);
  s.blocked = inI(dj_io::IN_BLOCKED);
  s.wnormal = inT(dj_io::IN_WALL_NORMAL);
  s.wkind = inI(dj_io::IN_WALL_KIND);
  s.wsize = inT(dj_io::IN_WALL_SIZE);
  s.wedge = inT(dj_io::IN_WALL_EDGE);
  s.dim = int(at.dim);
  s.all_plane = true;
  for (int wI = 0; wI < s.W; ++wI) s.all_plane = s.all_plane && s.wkind[wI] == dj_io::WK_PLANE;
  // the walls' and the clumps' drivers (drivers.py)
  const Driven<T> wdr = driven<T>(s.W, inI(dj_io::IN_WALL_DRIVER), inT(dj_io::IN_WALL_DRIVE),
                                  inT(dj_io::IN_WALL_ORIGIN), inT(dj_io::IN_WALL_MASS));
  const int K = int(count(dj_io::IN_CLUMP_MASS));
  const Driven<T> cdr = driven<T>(K, inI(dj_io::IN_CLUMP_DRIVER), inT(dj_io::IN_CLUMP_DRIVE),
                                  inT(dj_io::IN_CLUMP_ORIGIN), inT(dj_io::IN_CLUMP_MASS));
  s.pp = inT(dj_io::IN_PAIR_TABLE);
  s.wp = inT(dj_io::IN_WALL_TABLE);
  s.cq = inT(dj_io::IN_COHESION_TABLE);
  const int N = s.N, C = s.C, W = s.W, S = s.S;
  const T dt = s.dt;

  T *x = outT(dj_io::OUT_X), *v = outT(dj_io::OUT_V), *w = outT(dj_io::OUT_W), *a = outT(dj_io::OUT_A), *dw = outT(dj_io::OUT_DW);
  std::memcpy(x, inT(dj_io::IN_X), sizeof(T) * 3 * N);
  std::memcpy(v, inT(dj_io::IN_V), sizeof(T) * 3 * N);
  std::memcpy(w, inT(dj_io::IN_W), sizeof(T) * 3 * N);
  std::memcpy(a, inT(dj_io::IN_A), sizeof(T) * 3 * N);
  std::memcpy(dw, inT(dj_io::IN_DW), sizeof(T) * 3 * N);
  T* ref = outT(dj_io::OUT_REF);
  std::memcpy(ref, inT(dj_io::IN_REF), sizeof(T) * 3 * N);
  T *wpoint = outT(dj_io::OUT_WALL_POINT), *wvel = outT(dj_io::OUT_WALL_VELOCITY), *wxi = outT(dj_io::OUT_WALL_XI);
  std::memcpy(wpoint, inT(dj_io::IN_WALL_POINT), sizeof(T) * 3 * W);
  std::memcpy(wvel, inT(dj_io::IN_WALL_VELOCITY), sizeof(T) * 3 * W);
  std::memcpy(wxi, inT(dj_io::IN_WALL_XI), sizeof(T) * 3 * N * W);
  T* wacc = outT(dj_io::OUT_WALL_ACCEL);
  std::memcpy(wacc, inT(dj_io::IN_WALL_ACCEL), sizeof(T) * 3 * W);
  // clumps (state.Clumps): the bodies' point, velocity, acceleration and load, updated in
  // place; their members in grain order (mem_i; mpos[i]: i's rank there, -1 for a free grain)
  T *cpoint = outT(dj_io::OUT_CLUMP_POINT), *cvel = outT(dj_io::OUT_CLUMP_VELOCITY),
    *cacc = outT(dj_io::OUT_CLUMP_ACCEL), *cforce = outT(dj_io::OUT_CLUMP_FORCE);
  std::memcpy(cpoint, inT(dj_io::IN_CLUMP_POINT), sizeof(T) * 3 * K);
  std::memcpy(cvel, inT(dj_io::IN_CLUMP_VELOCITY), sizeof(T) * 3 * K);
  std::memcpy(cacc, inT(dj_io::IN_CLUMP_ACCEL), sizeof(T) * 3 * K);
  std::fill(cforce, cforce + 3 * K, T(0));
  const int32_t* cmem = inI(dj_io::IN_CLUMP_MEMBER);
  const T* coff = inT(dj_io::IN_CLUMP_OFFSET);
  std::vector<int32_t> mem_i, mpos(K ? N : 0, -1);
  for (int i = 0; K && i < N; ++i) {
    if (cmem[i] >= K)
      return ffi::Error::InvalidArgument("dem_jax native step: clump_member names clump " +
                                         std::to_string(cmem[i]) + " of " + std::to_string(K));
    if (cmem[i] >= 0) mpos[i] = int32_t(mem_i.size()), mem_i.push_back(i);
  }
  const int nm = int(mem_i.size());
  std::vector<T> xm(3 * size_t(nm)), Fm(3 * size_t(nm));  // members: x(t), total force
  for (int m = 0; m < nm; ++m)
    for (int c = 0; c < 3; ++c) xm[3 * m + c] = x[3 * size_t(mem_i[m]) + c];
  T *wforce = outT(dj_io::OUT_WALL_FORCE), *wtorque = outT(dj_io::OUT_WALL_TORQUE);
  T *pFn = outT(dj_io::OUT_PAIR_F_N), *pF = outT(dj_io::OUT_PAIR_FORCE);
  // probes: the last step's intermediate fields (contract test), empty unless asked
  const bool probe = at.probe != 0;
  T *prD = outT(dj_io::OUT_PROBE_D_N), *prN = outT(dj_io::OUT_PROBE_N);
  T *prTi = outT(dj_io::OUT_PROBE_TORQUE_I), *prTj = outT(dj_io::OUT_PROBE_TORQUE_J);
  T *prSp = outT(dj_io::OUT_PROBE_PAIR_SUM), *prSt = outT(dj_io::OUT_PROBE_TOTAL_SUM);
  if (probe) {
    std::fill(prD, prD + C, T(0));
    for (T* pr : {prN, prTi, prTj}) std::fill(pr, pr + 3 * size_t(C), T(0));
    for (T* pr : {prSp, prSt}) std::fill(pr, pr + 6 * size_t(N), T(0));
  }
  auto probe_sums = [&](int nb, const T* acc, T* dst) {  // [F(3), T(3)] of nb grains
    for (int q = 0; q < nb; ++q)
      for (int c = 0; c < 6; ++c) dst[6 * q + c] = acc[FS * q + c];
  };
  T t = sc[dj_io::SC_T], t_err = sc[dj_io::SC_T_ERR];
  const int32_t* iv = inI(dj_io::IN_INTS);
  int32_t step = iv[dj_io::IV_STEP], since = iv[dj_io::IV_SINCE_REBUILD],
          n_reb = iv[dj_io::IV_N_REBUILDS], bad = iv[dj_io::IV_BAD_STEP], overflow = 0;
  int32_t ov_step = iv[dj_io::IV_OVERLAP_STEP], hop_step = iv[dj_io::IV_HOP_STEP];

  // the incoming list, sorted by i (counting sort; history carried with its pair)
  std::vector<int32_t> off(N + 1, 0), jj;
  std::vector<T> xi, bd, wt;  // per pair: history (3), cohesion state [bonded, V], weight
  {
    const int32_t* idx = inI(dj_io::IN_IDX);
    const T* xi_in = inT(dj_io::IN_XI);
    const T* bd_in = inT(dj_io::IN_BOND);
    const T* wt_in = inT(dj_io::IN_WEIGHT);
    std::vector<int32_t> ii_, jj_;
    std::vector<T> xs_, bs_, ws_;
    for (int c = 0; c < C; ++c) {
      int i = idx[c], j = idx[C + c];
      if (i >= N || j >= N || i < 0 || j < 0 || i == j) continue;
      T sgn = T(1);
      if (i > j) std::swap(i, j), sgn = T(-1);
      ii_.push_back(i);
      jj_.push_back(j);
      for (int k = 0; k < 3; ++k) xs_.push_back(sgn * xi_in[3 * c + k]);
      for (int k = 0; k < 2; ++k) bs_.push_back(bd_in[2 * c + k]);
      ws_.push_back(wt_in[c]);
    }
    for (int i : ii_) off[i + 1]++;
    for (int i = 0; i < N; ++i) off[i + 1] += off[i];
    // rows sorted by j, as build_list makes them (the rebuild merges sorted rows)
    std::vector<int32_t> order(ii_.size());
    for (size_t m = 0; m < order.size(); ++m) order[m] = int32_t(m);
    std::sort(order.begin(), order.end(), [&](int32_t a, int32_t b) {
      return ii_[a] != ii_[b] ? ii_[a] < ii_[b] : jj_[a] < jj_[b];
    });
    jj.resize(ii_.size());
    xi.resize(3 * ii_.size());
    bd.resize(2 * ii_.size());
    wt.resize(ii_.size());
    for (size_t p = 0; p < order.size(); ++p) {
      const size_t m = order[p];
      jj[p] = jj_[m];
      wt[p] = ws_[m];
      for (int k = 0; k < 3; ++k) xi[3 * p + k] = xs_[3 * m + k];
      for (int k = 0; k < 2; ++k) bd[2 * p + k] = bs_[2 * m + k];
    }
  }

  // threads: as asked, or by default one per 6 000 listed pairs up to OpenMP's count (the
  // per-step synchronisation costs more than it saves on small scenes: measured 2 threads
  // slower than 1 at N = 1000 on the 2-core benchmark machine)
  int nt = threads > 0 ? int(threads)
                       : std::min(omp_get_max_threads(), std::max(1, int(off[N] / 6000)));
  nt = std::max(1, std::min(nt, 64));
  // per-thread sums of the pair forces and moments, [F(3), T(3), -, -] per grain (one
  // 32-byte slot in float32: a pair's scatter touches one cache line per grain)
  std::vector<T> FTth(size_t(nt) * FS * N);
  constexpr int GB = 256;  // grains per block of the grain loop
  std::vector<std::vector<T>> acc_th(nt, std::vector<T>(FS * GB));
  std::vector<std::vector<int32_t>> wc_th(nt, std::vector<int32_t>(GB + 1));
  std::vector<std::vector<T>> xo_th(nt, std::vector<T>(3 * GB));
  std::vector<int> mv_th(nt, 0);
  std::vector<std::vector<uint32_t>> fb_th(nt, std::vector<uint32_t>(GB));
  // bit wI of wbits[i]: the wall history of (i, wI) may be nonzero (walls >= 31 share bit 31)
  std::vector<uint32_t> wbits(N, 0u);
  for (int i = 0; i < N; ++i)
    for (int wI = 0; wI < W; ++wI) {
      const T* xw = wxi + 3 * (size_t(i) * W + wI);
      if (xw[0] != T(0) || xw[1] != T(0) || xw[2] != T(0)) wbits[i] |= 1u << (wI < 32 ? wI : 31);
    }
  bool any_per = s.per[0] || s.per[1] || s.per[2];
  T Ld[3], Lm[3];  // minimum image as displacement(): d - Lm nearbyint(d / Ld)
  for (int k = 0; k < 3; ++k) {
    Ld[k] = s.per[k] ? s.L[k] : T(1);
    Lm[k] = s.per[k] ? s.L[k] : T(0);
  }
  const int nblk = (N + GB - 1) / GB;
  std::vector<T> Wblk(size_t(nblk) * 6 * W + 1);  // per block of grains: wall force, moment
  std::vector<T> vh(3 * N), wh(3 * N);
  std::vector<int> nonfinite(nt);
  std::vector<std::vector<int32_t>> cand_th(nt, std::vector<int32_t>(TILE + 1));
  std::vector<std::vector<int32_t>> flag_th(nt, std::vector<int32_t>(TILE));
  T pm[3], iL[3];  // minimum image: d - pm rint(d iL), pm = iL = 0 on free axes
  for (int k = 0; k < 3; ++k) {
    pm[k] = s.per[k] ? s.L[k] : T(0);
    iL[k] = s.per[k] ? T(1) / s.L[k] : T(0);
  }
  std::vector<std::vector<T>> out_th(nt, std::vector<T>(N_OUT * LD));
  const PairKernel<T> kernel = pick<T>(s.normal, s.damping, s.tangential, coh);
  // cohesive pairs act up to D_form before contact, and while bonded up to rupture: the
  // candidate test widens by the largest formation distance and keeps every bonded pair
  T reach = T(0);
  if (coh) {
    const int kf = s.cohesion == COH_CAPILLARY || s.cohesion == COH_LIQUID ? 2 : 1;
    for (int c = 0; c < S * S; ++c) reach = std::max(reach, s.cq[4 * c + kf]);
  }
  std::vector<int32_t> rowof;  // pair -> i
  auto rows_from_off = [&]() {
    rowof.resize(off[N]);
    for (int i = 0; i < N; ++i)
      for (int p = off[i]; p < off[i + 1]; ++p) rowof[p] = i;
  };
  rows_from_off();
  const T half_skin2 = (T(0.5) * s.skin) * (T(0.5) * s.skin);
  std::vector<int32_t> noff, njj;
  std::vector<T> nxi, nbd, nwt;
  // liquid: the grains' reserves, per-grain scratch (reserve increments, bridge counts), the
  // pairs whose bond status changed in this step (per thread, in pair order)
  std::vector<T> res(inT(dj_io::IN_RESERVE), inT(dj_io::IN_RESERVE) + N), dres(N, T(0));
  std::vector<int32_t> nform(N, 0);
  std::vector<char> matched;
  std::vector<std::vector<int32_t>> ev_th(nt);
  bool rebuilt_now = false;  // this step rebuilt the list (RAY redistributes then)
  // capillary bridge constants per pair (cohesion()), none yet; reset at every rebuild
  const bool cap = s.cohesion == COH_CAPILLARY || s.cohesion == COH_LIQUID;
  std::vector<T> cc;
  auto reset_cache = [&]() {
    cc.assign(cap ? NC_CAP * size_t(off[N]) : 1, std::numeric_limits<T>::quiet_NaN());
  };
  reset_cache();

  std::vector<int> hop_th(nt, 0);
  std::vector<T> ov_th(nt, T(0));
  std::vector<T> Gbuf(size_t(GS) * N + 64 / sizeof(T));
  T* G = Gbuf.data();
  // (float and double only: a dual record need not reach a 64-byte boundary by steps of its size)
  while (std::is_floating_point<T>::value && reinterpret_cast<uintptr_t>(G) % 64) ++G;
  for (int i = 0; i < N; ++i) {
    G[GS * i + 3] = s.radius[i];
    G[GS * i + 7] = s.kappa * s.mass[i];
    G[GS * i + 11] = T(s.species[i]);
  }
  auto pack = [&](int i0, int i1) {
    pack_block(i1 - i0, x + 3 * size_t(i0), vh.data() + 3 * size_t(i0),
               wh.data() + 3 * size_t(i0), a + 3 * size_t(i0), G + GS * size_t(i0));
  };
  // periodic wrap of grains [b0, b0 + nb)
  auto wrap = [&](int b0, int nb) {
    T* X = x + 3 * size_t(b0);
    for (int q = 0; q < nb; ++q)
      for (int k = 0; k < 3; ++k)
        if (s.per[k]) {
          T r = std::fmod(X[3 * q + k] - s.lo[k], s.L[k]);
          if (r != T(0) && ((r < T(0)) != (s.L[k] < T(0)))) r = r + s.L[k];
          X[3 * q + k] = s.lo[k] + r;
        }
  };
  // drift's checks of grains b0 + [qa, qb): a step over R/2 (hp; XO the squared step of each
  // coordinate, indexed from b0) and a move over skin/2 since the last build (mv)
  auto drift_checks = [&](int b0, int qa, int qb, const T* __restrict XO, int& hp, int& mv) {
    const T* __restrict X = x + 3 * size_t(b0);
    const T* __restrict Rb = s.radius + b0;
    for (int q = qa; q < qb; ++q)
      hp |= (XO[3 * q] + XO[3 * q + 1]) + XO[3 * q + 2] > T(0.25) * Rb[q] * Rb[q];
    const T* __restrict RF = ref + 3 * size_t(b0);
    const T l0 = s.lo[0], l1 = s.lo[1], l2 = s.lo[2];
    const T m0 = Lm[0], m1 = Lm[1], m2 = Lm[2], q0 = Ld[0], q1 = Ld[1], q2 = Ld[2];
    for (int q = qa; q < qb; ++q) {
      T d0 = (X[3 * q] - l0) - RF[3 * q];
      T d1 = (X[3 * q + 1] - l1) - RF[3 * q + 1];
      T d2 = (X[3 * q + 2] - l2) - RF[3 * q + 2];
      d0 = d0 - m0 * std::nearbyint(d0 / q0);
      d1 = d1 - m1 * std::nearbyint(d1 / q1);
      d2 = d2 - m2 * std::nearbyint(d2 / q2);
      mv |= ((d0 * d0 + d1 * d1) + d2 * d2) > half_skin2;
    }
  };
  // drift of grains [b0, b0 + nb) to x(t+dt), v(t+dt/2), w(t+dt/2) (eqs. 2.30-2.32), periodic
  // wrap, record packing, the checks; XO: scratch of 3 nb. Clump members: their values are
  // replaced (and checked) by clumps_drift()
  auto drift = [&](int b0, int nb, T* __restrict XO, int& hp, int& mv) {
    T* X = x + 3 * size_t(b0);
    drift_block(3 * nb, X, v + 3 * size_t(b0), a + 3 * size_t(b0), w + 3 * size_t(b0),
                dw + 3 * size_t(b0), vh.data() + 3 * size_t(b0), wh.data() + 3 * size_t(b0), XO,
                dt);
    if (any_per) wrap(b0, nb);
    pack(b0, b0 + nb);
    if (!nm) {
      drift_checks(b0, 0, nb, XO, hp, mv);
      return;
    }
    for (int qa = 0; qa < nb;) {  // the runs of free grains
      if (mpos[b0 + qa] >= 0) {
        ++qa;
        continue;
      }
      int qb = qa;
      while (qb < nb && mpos[b0 + qb] < 0) ++qb;
      drift_checks(b0, qa, qb, XO, hp, mv);
      qa = qb;
    }
  };
  // clumps (integrate.py drift, bodies, kick): rigid, translation only; the members are
  // blocked grains (a = 0 in the grain loop) whose position and velocity follow their clump.
  // clumps_drift (after the clumps' first half): x = wrap(point + offset), v(t+dt/2) = the
  // clump's, the records' a(t) the clump's (the dashpot's predictor), and the drift's checks
  // on the step x(t) + v dt + a dt^2/2 the grain would have made (integrate.drift's hop)
  int hop_cl = 0, mv_cl = 0, nf_cl = 0;
  auto clumps_drift = [&]() {
    hop_cl = mv_cl = 0;
    for (int m = 0; m < nm; ++m) {
      const int i = mem_i[m], k = cmem[i];
      T* X = x + 3 * size_t(i);
      T xo2[3];
      for (int c = 0; c < 3; ++c) {
        const T xo = xm[3 * m + c], xn = (xo + v[3 * i + c] * dt) + ((T(0.5) * a[3 * i + c]) * dt) * dt;
        xo2[c] = (xn - xo) * (xn - xo);
        X[c] = cpoint[3 * k + c] + coff[3 * i + c];
        vh[3 * i + c] = cvel[3 * k + c];
      }
      if (any_per) wrap(i, 1);
      for (int c = 0; c < 3; ++c) xm[3 * m + c] = X[c];
      drift_checks(i, 0, 1, xo2, hop_cl, mv_cl);
      pack(i, i + 1);
      for (int c = 0; c < 3; ++c) G[GS * size_t(i) + 12 + c] = cacc[3 * k + c];
    }
  };
  // clumps_bodies (bodies, kick): each clump's load, the resultant of its members' total
  // forces (integrate._clump_reaction, summed in grain order), its drivers' second half, and
  // the members' v(t+dt) = the clump's
  auto clumps_bodies = [&]() {
    std::fill(cforce, cforce + 3 * K, T(0));
    for (int m = 0; m < nm; ++m)
      for (int c = 0; c < 3; ++c) cforce[3 * cmem[mem_i[m]] + c] += Fm[3 * m + c];
    second_half(cdr, s.g, dt, cforce, cvel, cacc, t);
    nf_cl = 0;
    for (int m = 0; m < nm; ++m) {
      const int i = mem_i[m], k = cmem[i];
      for (int c = 0; c < 3; ++c) {
        v[3 * i + c] = cvel[3 * k + c];
        nf_cl |= !(v[3 * i + c] - v[3 * i + c] == T(0));
      }
    }
  };
  // wall_contacts, its serial end (one thread): the walls' loads summed in block order
  // (deterministic whatever thread took which block)
  auto wall_loads = [&]() {
    for (int wI = 0; wI < W; ++wI)
      for (int k = 0; k < 6; ++k) {
        T acc = T(0);
        for (int b = 0; b < nblk; ++b) acc += Wblk[size_t(b) * 6 * W + 6 * wI + k];
        (k < 3 ? wforce[3 * wI + k] : wtorque[3 * wI + k - 3]) = acc;
      }
  };
  // checks, end of a step (one thread): integrity and finiteness flags, step counter
  auto checks = [&]() {
    if (ov_step < 0) {
      T ov = T(0);
      for (int th = 0; th < nt; ++th) ov = std::max(ov, ov_th[th]);
      if (ov > T(1)) ov_step = step;
    }
    step += 1;
    if (bad < 0) {
      int nf = nf_cl;
      for (int th = 0; th < nt; ++th) nf |= nonfinite[th];
      if (nf) bad = step - 1;
    }
  };
  // drift, serial share (one thread): the clock (Kahan sum), the walls' and clumps' drivers'
  // first half (first_half), the clumps' members, the hop flag of this step's drift
  auto drift_serial = [&]() {
    T y = dt - t_err;
    T t_new = t + y;
    t_err = (t_new - t) - y;
    t = t_new;
    if (K) {
      first_half(cdr, dt, cpoint, cvel, cacc, t);
      clumps_drift();
    }
    first_half(wdr, dt, wpoint, wvel, wacc, t);
    int hop = hop_cl;
    for (int th = 0; th < nt; ++th) hop |= hop_th[th];
    if (hop && hop_step < 0) hop_step = step;
  };
  // --- the liquid exchange (dem_jax/liquid.py; RAY, RES+, RES0) ---------------------------
  // eq. 3.4: a bridge's volume V onto its grains' reserve increments, V R_i/(R_i + R_j) to i
  // and the rest to j
  auto split_share = [&](int pk, T V) {
    const int i = rowof[pk], j = jj[pk];
    const T Ri = s.radius[i], Rj = s.radius[j];
    const T ai = V * Ri / (Ri + Rj);
    dres[i] += ai;
    dres[j] += V - ai;
  };
  auto add_shares = [&](int pk) {  // reserve + increments (each grain once: dres back to 0)
    for (int g : {rowof[pk], jj[pk]}) {
      res[g] = res[g] + dres[g];
      dres[g] = T(0);
    }
  };
  // liquid.released_by_drop: the bonded pairs of the old list (P_old pairs) not matched in
  // the new one are ruptures, their volume split onto the reserves
  auto split_onto = [&](const std::vector<char>& found, int P_old) {
    for (int o = 0; o < P_old; ++o)
      if (!found[o] && bd[2 * o] > T(0)) split_share(o, bd[2 * o + 1]);
    for (int o = 0; o < P_old; ++o)
      if (!found[o] && bd[2 * o] > T(0)) add_shares(o);
  };
  // RAY (eqs. 3.2-3.3): all the liquid (bridges + reserves) onto the present bridges, V
  // proportional to weight R_i R_j (R_i + R_j); nothing changes while no bridge is present
  auto ray = [&]() {
    const int P_ = off[N];
    using A = typename Wide<T>::type;  // double (the dual type: itself)
    A sV = 0.0, sR = 0.0, S_ = 0.0;
    for (int p = 0; p < P_; ++p) {
      if (!(bd[2 * p] > T(0))) continue;
      const T Ri = s.radius[rowof[p]], Rj = s.radius[jj[p]];
      sV += A(bd[2 * p + 1]);
      S_ += A(((wt[p] * Ri) * Rj) * (Ri + Rj));
    }
    for (int g = 0; g < N; ++g) sR += A(res[g]);
    if (!(S_ > A(0.0))) return;
    const A tot = sV + sR;
    for (int p = 0; p < P_; ++p) {
      const T Ri = s.radius[rowof[p]], Rj = s.radius[jj[p]];
      const A ind = bd[2 * p] > T(0) ? A(((wt[p] * Ri) * Rj) * (Ri + Rj)) : A(0.0);
      bd[2 * p + 1] = T(ind / S_ * tot);
    }
    std::fill(res.begin(), res.end(), T(0));
  };
  // one step's exchange (liquid.update), after the laws updated the bond status: the pairs
  // whose status changed are in ev_th (in pair order). done: steps completed so far.
  std::vector<T> take;
  auto exchange = [&](int32_t done) {
    // ruptures: the volume onto the reserves (eq. 3.4)
    for (auto& ev : ev_th)
      for (int pk : ev)
        if (!(bd[2 * pk] > T(0))) {
          split_share(pk, bd[2 * pk + 1]);
          bd[2 * pk + 1] = T(0);
        }
    for (auto& ev : ev_th)
      for (int pk : ev)
        if (!(bd[2 * pk] > T(0))) add_shares(pk);
    // formations (status 0 -> 1)
    auto formed = [&](int pk) { return bd[2 * pk] > T(0); };
    if (liquid == LIQ_RESP) {
      // a bridge formed by contact takes its grains' reserves, shared equally among the
      // bridges a grain forms in this step; none forms from empty reserves
      auto dry = [&](int pk) { return formed(pk) && !(bd[2 * pk + 1] > T(0)); };
      for (auto& ev : ev_th)
        for (int pk : ev)
          if (dry(pk)) nform[rowof[pk]]++, nform[jj[pk]]++;
      take.clear();
      auto share = [&](int g) { return nform[g] > 0 ? res[g] / T(nform[g]) : T(0); };
      for (auto& ev : ev_th)
        for (int pk : ev)
          if (dry(pk)) take.push_back(share(rowof[pk]) + share(jj[pk]));
      for (auto& ev : ev_th)
        for (int pk : ev)
          if (dry(pk))
            for (int g : {rowof[pk], jj[pk]})
              if (nform[g] > 0) res[g] = T(0), nform[g] = 0;
      size_t m = 0;
      for (auto& ev : ev_th)
        for (int pk : ev)
          if (dry(pk)) {
            const T tk = take[m++];
            if (tk > T(0)) {
              bd[2 * pk + 1] = tk;
              wt[pk] = T(1);
            } else {
              bd[2 * pk] = T(0);
            }
          }
    } else if (liquid == LIQ_RES0) {  // no bridge ever re-forms
      for (auto& ev : ev_th)
        for (int pk : ev)
          if (formed(pk)) bd[2 * pk] = T(0), bd[2 * pk + 1] = T(0);
    } else if (liquid == LIQ_RAY) {  // a new bridge holds no liquid until the redistribution
      for (auto& ev : ev_th)
        for (int pk : ev)
          if (formed(pk)) wt[pk] = T(1);
    }
    for (auto& ev : ev_th) ev.clear();
    if (liquid == LIQ_RAY && (liq_every > 0 ? done % liq_every == 0 : rebuilt_now)) ray();
  };
  // update_list (thesis §2.3.7.1): rebuild when a grain moved more than skin/2 since the last
  // build (or every n_regen steps), the pair state carried by pair key; overflow stops
  auto update_list = [&]() {
    bool moved = mv_cl;  // a grain moved more than skin/2 since the last build
    for (int th = 0; th < nt; ++th) moved = moved || mv_th[th];
    bool rebuild = moved;
    if (s.n_regen > 0) rebuild = rebuild || since + 1 >= s.n_regen;
    rebuilt_now = false;
    if (rebuild && !build_list(s, x, noff, njj)) {
      overflow = 1;
    } else if (rebuild) {
      rebuilt_now = true;
      nxi.assign(3 * size_t(noff[N]), T(0));
      nbd.assign(2 * size_t(noff[N]), T(0));
      nwt.assign(size_t(noff[N]), T(0));
      if (liquid) matched.assign(size_t(off[N]), 0);
      if (keep) {  // both rows sorted by j: one merge per grain
        for (int i = 0; i < N; ++i) {
          int o = off[i];
          for (int p = noff[i]; p < noff[i + 1]; ++p) {
            while (o < off[i + 1] && jj[o] < njj[p]) ++o;
            if (o < off[i + 1] && jj[o] == njj[p]) {
              for (int k = 0; k < 3; ++k) nxi[3 * p + k] = xi[3 * o + k];
              for (int k = 0; k < 2; ++k) nbd[2 * p + k] = bd[2 * o + k];
              nwt[p] = wt[o];
              if (liquid) matched[o] = 1;
            }
          }
        }
      }
      if (liquid) {  // liquid.released_by_drop: a bridge left out of the new list is a
                     // rupture, its volume split onto its grains' reserves (eq. 3.4)
        split_onto(matched, off[N]);
      }
      off.swap(noff);
      jj.swap(njj);
      xi.swap(nxi);
      bd.swap(nbd);
      wt.swap(nwt);
      reset_cache();
      rows_from_off();
      for (int i = 0; i < N; ++i)
        for (int k = 0; k < 3; ++k) ref[3 * i + k] = x[3 * i + k] - s.lo[k];
      since = 0;
      n_reb += 1;
    } else {
      since += 1;
    }
  };
  int P = off[N];
  // One team of threads for the whole call (a fork per step cost ~0.06 ms on 2 cores).
  // One step, the stages of dem_jax/integrate.py step() in the same order:
  //   drift          per grain block: drift() (fused into the previous step's grain loop but
  //                  for the first step); one thread: drift_serial() (clock, clumps and their
  //                  members: clumps_drift(), walls)
  //   update_list    one thread: update_list()
  //   pair_geometry, pair_laws   each thread its block of pairs: the candidate test, then
  //                  pair_kernel() (geometry and laws of a tile, vectorised)
  //   scatter        onto per-thread sums (then a barrier; reduced per grain block)
  //   wall_contacts  per grain block: wall_flags() test, then the exact law; the clump
  //                  members' total forces
  //   kick           per grain block: kick_block() (then the next step's drift())
  //   bodies         one thread, after the grain loop: wall_loads() (the end of
  //                  wall_contacts), then second_half() (force-driven walls' second half from
  //                  those loads), clumps_bodies() (the clumps' loads and second half, the
  //                  members' kick); the free grains' kick reads none of it, so it may run
  //                  first, and a member's fused drift is replaced by clumps_drift()
  //   checks         one thread: checks()
  // (wall_loads, bodies, checks run at the start of the next step's serial section, or at
  // the end of the call)
#pragma omp parallel num_threads(nt)
  {
  const int tid = omp_get_thread_num();
  for (int64_t it = 0; it < n_steps; ++it) {
    const bool last = it == n_steps - 1;
    if (it == 0) {  // the first drift (later ones are fused into the previous grain loop)
      int hp = 0, mv = 0;
#pragma omp for schedule(static) nowait
      for (int blk = 0; blk < nblk; ++blk)
        drift(blk * GB, std::min(N - blk * GB, GB), xo_th[tid].data(), hp, mv);
      hop_th[tid] = hp;
      mv_th[tid] = mv;
#pragma omp barrier
    }
#pragma omp single
    {
    if (it > 0) {
      wall_loads();
      second_half(wdr, s.g, dt, wforce, wvel, wacc, t);
      if (K) clumps_bodies();
      checks();
      if (liquid) exchange(step);
    }
    drift_serial();
    DJ_TIC(tr);
    update_list();
    DJ_TOC(6, tr);
    P = off[N];
    }  // (single: implicit barrier)
    if (overflow) break;
    // pair_geometry, pair_laws, scatter; per-thread accumulators, reduced in a fixed order
    {
      T* FT = FTth.data() + size_t(tid) * FS * N;
      std::fill(FT, FT + FS * N, T(0));
      // a contiguous block of pairs per thread: candidates (centres closer than the sum of
      // the radii, with a margin: the kernel applies the exact test D_n < 0), forces
      // (vectorised), then the scatter onto the grains
      const int p0 = int((long long)P * tid / nt), p1 = int((long long)P * (tid + 1) / nt);
      int32_t* cand = cand_th[tid].data();
      PairSrc<T> psrc{cand, rowof.data(), jj.data(), G, xi.data(), bd.data(), s.pp, s.cq,
                      wt.data(), cc.data(), S, {Lm[0], Lm[1], Lm[2]}, {Ld[0], Ld[1], Ld[2]}};
      std::vector<int32_t>& ev = ev_th[tid];  // bond status changes (liquid exchange)
      T ovl = T(0);
      T* o = out_th[tid].data();
      DJ_TIC(tp);
      for (int p = p0; p < p1;) {
        int nc = 0;
        const int pe = std::min(p1, p + TILE);
        const int m = pe - p;
        // contact test of a tile of pairs (vectorised, gathers): centres closer than the sum of
        // the radii with a margin (the kernel applies the exact test D_n < 0); history reset
        // for the others
        const int32_t* __restrict ri = rowof.data() + p;
        const int32_t* __restrict rj = jj.data() + p;
        const T* __restrict Gp = G;
        int32_t* __restrict fl = flag_th[tid].data();
        for (int q = 0; q < m; ++q) {
          const int i = ri[q], j = rj[q];
          T d2 = T(0);
          for (int c = 0; c < 3; ++c) {
            T d = Gp[GS * i + c] - Gp[GS * j + c];
            d = d - pm[c] * std::nearbyint(d * iL[c]);
            d2 = d2 + d * d;
          }
          const T rs = (Gp[GS * i + 3] + Gp[GS * j + 3]) + reach;
          fl[q] = d2 < rs * rs * T(1.0001);
        }
        if (coh) {
          T* __restrict bq = bd.data() + 2 * size_t(p);
          for (int q = 0; q < m; ++q) {
            fl[q] |= bq[2 * q] > T(0);
            if (!fl[q]) bq[2 * q + 1] = T(0);  // an unbonded bridge holds no liquid
          }
        }
        if (s.tangential == 2) {
          T* __restrict xq = xi.data() + 3 * size_t(p);
          for (int q = 0; q < m; ++q) {
            const T keep = fl[q] ? T(1) : T(0);
            for (int c = 0; c < 3; ++c) xq[3 * q + c] *= keep;
          }
        }
        if (last) {
          std::fill(pFn + p, pFn + pe, T(0));
          std::fill(pF + 3 * size_t(p), pF + 3 * size_t(pe), T(0));
          if (probe)  // the geometry of every listed pair (the kernel sees the candidates)
            for (int q = 0; q < m; ++q) {
              prD[p + q] = pair_geometry(Gp, GS * ri[q], GS * rj[q], Lm[0], Lm[1], Lm[2],
                                         Ld[0], Ld[1], Ld[2], prN + 3 * size_t(p + q));
            }
        }
        for (int q = 0; q < m; ++q) {
          cand[nc] = p + q;
          nc += fl[q];
        }
        p = pe;
        DJ_TOC(0, tp);
        kernel(nc, psrc, o, dt, s.cohesion);
        DJ_TOC(2, tp);
        for (int k = 0; k < nc; ++k) ovl = std::max(ovl, o[O_OV * LD + k]);
        for (int k = 0; k < nc; ++k) {  // scatter onto the grains
          const int pk = cand[k], i = rowof[pk], j = jj[pk];
          T* __restrict Fi = FT + FS * size_t(i);
          T* __restrict Fj = FT + FS * size_t(j);
          for (int c = 0; c < 3; ++c) {
            const T f = o[(O_F + c) * LD + k];
            Fi[c] += f;
            Fj[c] -= f;
          }
          if (s.tangential) {
            for (int c = 0; c < 3; ++c) {
              Fi[3 + c] += o[(O_TI + c) * LD + k];
              Fj[3 + c] += o[(O_TJ + c) * LD + k];
            }
          }
          if (s.tangential == 2)
            for (int c = 0; c < 3; ++c) xi[3 * pk + c] = o[(O_XI + c) * LD + k];
          if (coh) {
            if (liquid && (bd[2 * pk] > T(0)) != (o[O_BD * LD + k] > T(0))) ev.push_back(pk);
            bd[2 * pk] = o[O_BD * LD + k];
            bd[2 * pk + 1] = o[O_V * LD + k];
          }
          if (last) {
            pFn[pk] = o[O_FN * LD + k];
            for (int c = 0; c < 3; ++c) pF[3 * pk + c] = o[(O_F + c) * LD + k];
            if (probe)
              for (int c = 0; c < 3; ++c) {
                prTi[3 * pk + c] = o[(O_TI + c) * LD + k];
                prTj[3 * pk + c] = o[(O_TJ + c) * LD + k];
              }
          }
        }
        DJ_TOC(3, tp);
      }
      ov_th[tid] = ovl;
#pragma omp barrier
      DJ_TOC(4, tp);
      // scatter (reduction of the per-thread sums), wall_contacts, kick (eqs. 2.33-2.37)
      int nf = 0, hp = 0;
      T ovw = T(0);
      // grains in blocks, shared out as the threads come free (the walls make some blocks
      // dearer): sums (vectorised), walls (a vectorised test with a margin, the exact law for
      // the few close grains), then kick and next drift. The wall loads are summed per block,
      // then over the blocks in order: deterministic whatever thread takes which block.
      T* __restrict acc = acc_th[tid].data();
      int32_t* __restrict wc = wc_th[tid].data();
      T* __restrict XO = xo_th[tid].data();
      uint32_t* __restrict fb = fb_th[tid].data();
      int mv = 0;
#pragma omp for schedule(dynamic, 1) nowait
      for (int blk = 0; blk < nblk; ++blk) {
        const int b0 = blk * GB, nb = std::min(N - b0, GB);
        T* Wl = Wblk.data() + size_t(blk) * 6 * W;
        std::fill(Wl, Wl + 6 * W, T(0));
        {
          const T* __restrict src = FTth.data() + FS * size_t(b0);
          for (int q = 0; q < FS * nb; ++q) acc[q] = src[q];
          for (int th = 1; th < nt; ++th) {
            const T* __restrict srt = src + size_t(th) * FS * N;
            for (int q = 0; q < FS * nb; ++q) acc[q] += srt[q];
          }
        }
        DJ_TOC(11, tp);
        if (last && probe) probe_sums(nb, acc, prSp + 6 * size_t(b0));  // after scatter
        // walls a grain is close to: bit wI of fb[q] (a vectorised test with a margin; the
        // exact law below decides contact)
        std::fill(fb, fb + nb, 0u);
        for (int wI = 0; wI < W; ++wI) {
          const T* n = s.wnormal + 3 * wI;
          const T* wp = wpoint + 3 * wI;
          if (s.wkind[wI] == dj_io::WK_SEGMENT) {  // (few grains near a door: the exact law)
            const int bit = wI < 32 ? wI : 31;
            for (int q = 0; q < nb; ++q) {
              const T Rq = s.radius[b0 + q];
              T n_[3], dx_[3];
              const T D_n = segment_geometry(s, wI, x + 3 * size_t(b0 + q), Rq, wp, n_, dx_);
              fb[q] |= uint32_t(D_n < T(1e-3) * Rq) << bit;
            }
            continue;
          }
          if (s.wkind[wI] == dj_io::WK_PLANE) {
            wall_flags(nb, x + 3 * size_t(b0), s.radius + b0, n[0], n[1], n[2], wp[0], wp[1],
                       wp[2], pm[0], pm[1], pm[2], iL[0], iL[1], iL[2], wI < 32 ? wI : 31, fb);
            continue;
          }
          const T* sz = s.wsize + 4 * wI;  // axisymmetric: a bound of the distance, a margin
          axi_wall_flags(nb, x + 3 * size_t(b0), s.radius + b0, n[0], n[1], n[2], wp[0], wp[1],
                         wp[2], pm[0], pm[1], pm[2], iL[0], iL[1], iL[2], sz[0], sz[1], sz[2],
                         sz[3], wI < 32 ? wI : 31, fb);
        }
        if (s.tangential == 2) {  // history of the walls a grain is away from: zero
          for (int q = 0; q < nb; ++q) {
            const int i = b0 + q;
            uint32_t clear = W > 32 ? ~0u : wbits[i] & ~fb[q];
            if (!clear) continue;
            T* xw = wxi + 3 * size_t(i) * W;
            for (int wI = 0; wI < W; ++wI)
              if ((clear >> (wI < 32 ? wI : 31)) & 1u && !((fb[q] >> (wI < 32 ? wI : 31)) & 1u))
                xw[3 * wI] = xw[3 * wI + 1] = xw[3 * wI + 2] = T(0);
            wbits[i] = fb[q];
          }
        }
        int ncw = 0;
        for (int q = 0; q < nb; ++q) {
          wc[ncw] = q;
          ncw += fb[q] != 0u;
        }
        DJ_TOC(15, tp);
        for (int m = 0; m < ncw; ++m) {
          const int q = wc[m], i = b0 + q;
          for (int wI = 0; wI < W; ++wI) {
            if (!((fb[q] >> (wI < 32 ? wI : 31)) & 1u)) continue;
            const T* wp = wpoint + 3 * wI;
            const T Ri = s.radius[i], mi = s.kappa * s.mass[i];
            T n[3], dx[3];
            const T D_n = wall_geometry(s, wI, x + 3 * i, Ri, wp, n, dx);
            T* xw = wxi + 3 * (size_t(i) * W + wI);
            if (!(D_n < T(0))) {
              if (s.tangential == 2) xw[0] = xw[1] = xw[2] = T(0);
              continue;
            }
            ovw = std::max(ovw, -D_n / Ri);
            T rn_i[3] = {-Ri * n[0], -Ri * n[1], -Ri * n[2]}, ci[3];
            cross3(wh.data() + 3 * i, rn_i, ci);
            T v_rel[3];
            for (int k = 0; k < 3; ++k) v_rel[k] = (vh[3 * i + k] + ci[k]) - wvel[3 * wI + k];
            const T* qq = s.wp + 4 * (size_t(s.species[i]) * W + wI);
            T F_n = T(0), Ft[3] = {T(0), T(0), T(0)};
            // the dashpot's velocity predictor (a clump member: its clump's a)
            const T a_n = dot3(nm && mpos[i] >= 0 ? cacc + 3 * cmem[i] : a + 3 * i, n);
            wall_contact(s, D_n, n, v_rel, mi, Ri, qq, xw, F_n, Ft, dt, a_n);
            T f[3] = {F_n * n[0] + Ft[0], F_n * n[1] + Ft[1], F_n * n[2] + Ft[2]};
            for (int k = 0; k < 3; ++k) acc[FS * q + k] += f[k];
            if (s.tangential) {
              T ti[3];
              cross3(rn_i, Ft, ti);
              for (int k = 0; k < 3; ++k) acc[FS * q + 3 + k] += ti[k];
            }
            // reaction on the wall, and its moment about the wall point (contact at x - R n)
            // (walls.forces: the plane-only scene takes the image of the contact point,
            // the others dx - R n)
            T cpt[3] = {x[3 * i] + rn_i[0], x[3 * i + 1] + rn_i[1], x[3 * i + 2] + rn_i[2]},
              arm[3] = {dx[0] + rn_i[0], dx[1] + rn_i[1], dx[2] + rn_i[2]}, tw[3],
              mf[3] = {-f[0], -f[1], -f[2]};
            if (s.all_plane) displacement(s, cpt, wp, arm);
            cross3(arm, mf, tw);
            for (int k = 0; k < 3; ++k) {
              Wl[6 * wI + k] += mf[k];
              Wl[6 * wI + 3 + k] += tw[k];
            }
          }
        }
        DJ_TOC(12, tp);
        if (last && probe) probe_sums(nb, acc, prSt + 6 * size_t(b0));  // after wall_contacts
        if (nm)  // clump members: their total force (the clumps' loads: clumps_bodies)
          for (int q = 0; q < nb; ++q) {
            const int m = mpos[b0 + q];
            if (m >= 0)
              for (int c = 0; c < 3; ++c) Fm[3 * m + c] = acc[FS * q + c];
          }
        // kick to v(t+dt), w(t+dt) (eqs. 2.33-2.37) and, but after the last step, the next
        // step's drift (eqs. 2.30-2.32; periodic wrap and list check below)
        {
          const T* __restrict ms = s.mass + b0;
          const T* __restrict in_ = s.inertia + b0;
          const int32_t* __restrict bl = s.blocked + b0;
          T* __restrict X = x + 3 * size_t(b0);
          T* __restrict V = v + 3 * size_t(b0);
          T* __restrict Wv = w + 3 * size_t(b0);
          T* __restrict A = a + 3 * size_t(b0);
          T* __restrict DW = dw + 3 * size_t(b0);
          T* __restrict VH = vh.data() + 3 * size_t(b0);
          T* __restrict WH = wh.data() + 3 * size_t(b0);
          const bool tq = s.tangential != 0;
          const T dtl = dt;
          const T g0_ = s.g[0], g1_ = s.g[1], g2_ = s.g[2], kap = s.kappa;
          nf |= kick_block(nb, acc, ms, in_, bl, tq, g0_, g1_, g2_, kap, X, VH, WH, A, DW, V, Wv,
                           dtl);
          DJ_TOC(13, tp);
          if (!last) drift(b0, nb, XO, hp, mv);
          DJ_TOC(14, tp);
        }
      }
      DJ_TOC(5, tp);
      nonfinite[tid] = nf;
      mv_th[tid] = mv;
      hop_th[tid] = hp;
      ov_th[tid] = std::max(ov_th[tid], ovw);
    }
#pragma omp barrier
  }
  }  // (parallel)
  if (!overflow && n_steps > 0) {
    wall_loads();
    second_half(wdr, s.g, dt, wforce, wvel, wacc, t);
    if (K) clumps_bodies();
    checks();
    if (liquid) exchange(step);
  }

#ifdef DJ_PROF
  {
    const char* nm[] = {"test", "-", "kernel", "scatter", "barrier", "-", "rebuild", "-", "-",
                        "-", "-", "grain sums", "walls (exact)", "kick", "drift+check+pack",
                        "walls (test)"};
    for (int k = 0; k < 16; ++k) {
      if (dj_prof[k] > 0) std::fprintf(stderr, "%s %.3f ms/step  ", nm[k], 1e3 * dj_prof[k] / n_steps);
      dj_prof[k] = 0;
    }
    std::fprintf(stderr, "\n");
  }
#endif
  // the list back in the JAX layout (2, C), padded with N
  int32_t* idx = outI(dj_io::OUT_IDX);
  T* xi_out = outT(dj_io::OUT_XI);
  T* bd_out = outT(dj_io::OUT_BOND);
  T* wt_out = outT(dj_io::OUT_WEIGHT);
  std::copy(res.begin(), res.end(), outT(dj_io::OUT_RESERVE));
  P = off[N];
  for (int p = 0; p < C; ++p) {
    wt_out[p] = p < P ? wt[p] : T(0);
    idx[p] = p < P ? rowof[p] : N;
    idx[C + p] = p < P ? jj[p] : N;
    for (int k = 0; k < 3; ++k) xi_out[3 * p + k] = p < P && keep_xi ? xi[3 * p + k] : T(0);
    for (int k = 0; k < 2; ++k) bd_out[2 * p + k] = p < P && coh ? bd[2 * p + k] : T(0);
    if (p >= P) {
      pFn[p] = T(0);
      pF[3 * p] = pF[3 * p + 1] = pF[3 * p + 2] = T(0);
    }
  }
  T* sc_out = outT(dj_io::OUT_SCALARS);
  sc_out[dj_io::SO_T] = t;
  sc_out[dj_io::SO_T_ERR] = t_err;
  int32_t* io = outI(dj_io::OUT_INTS);
  io[dj_io::IO_STEP] = step;
  io[dj_io::IO_SINCE_REBUILD] = since;
  io[dj_io::IO_N_REBUILDS] = n_reb;
  io[dj_io::IO_BAD_STEP] = bad;
  io[dj_io::IO_OVERFLOW] = overflow;
  io[dj_io::IO_OVERLAP_STEP] = ov_step;
  io[dj_io::IO_HOP_STEP] = hop_step;
  return ffi::Error::Success();
}

// Every buffer against the declaration (engine_io.h): count, dtype and size, so that a
// call built from another table is refused instead of read wrongly.
ffi::Error check_fields(ffi::RemainingArgs args, ffi::RemainingRets rets, const dj_io::Attrs& at,
                        ffi::DataType real, size_t extra_in = 0, size_t extra_out = 0) {
  if (args.size() != dj_io::IN_COUNT + extra_in || rets.size() != dj_io::OUT_COUNT + extra_out)
    return ffi::Error::InvalidArgument(
        "dem_jax native step: expected " + std::to_string(int(dj_io::IN_COUNT)) + " inputs, " +
        std::to_string(int(dj_io::OUT_COUNT)) + " outputs (interface " DJ_IO_SIGNATURE ")");
  auto in = [&](int k) { return args.get<ffi::AnyBuffer>(k).value(); };
  const int64_t N = int64_t(in(dj_io::IN_RADIUS).element_count());
  const int64_t C = int64_t(in(dj_io::IN_IDX).element_count() / 2);
  const int64_t W = int64_t(in(dj_io::IN_WALL_POINT).element_count() / 3);
  const int64_t S = std::llround(std::sqrt(double(in(dj_io::IN_PAIR_TABLE).element_count() / 4)));
  const int64_t Q = at.probe ? C : 0, M = at.probe ? N : 0;
  const int64_t K = int64_t(in(dj_io::IN_CLUMP_MASS).element_count());
  auto size = [&](const dj_io::Field& f) {
    int64_t n = 1;
    for (int r = 0; r < f.rank; ++r) {
      const int d = f.dims[r];
      n *= d >= 0 ? d : d == dj_io::DIM_N ? N : d == dj_io::DIM_C ? C : d == dj_io::DIM_W ? W
           : d == dj_io::DIM_S ? S : d == dj_io::DIM_Q ? Q : d == dj_io::DIM_M ? M : K;
    }
    return n;
  };
  auto check = [&](const dj_io::Field& f, ffi::DataType t, size_t n, const char* io) {
    const ffi::DataType want = f.kind == 'I' ? ffi::DataType::S32 : real;
    if (t != want || int64_t(n) != size(f))
      return ffi::Error::InvalidArgument(std::string("dem_jax native step: ") + io + " '" +
                                         f.name + "' has the wrong dtype or size (" +
                                         std::to_string(n) + " elements, expected " +
                                         std::to_string(size(f)) + ")");
    return ffi::Error::Success();
  };
  for (int k = 0; k < dj_io::IN_COUNT; ++k) {
    auto b = in(k);
    ffi::Error e = check(dj_io::IN_FIELDS[k], b.element_type(), b.element_count(), "input");
    if (e.failure()) return e;
  }
  for (int k = 0; k < dj_io::OUT_COUNT; ++k) {
    auto b = rets.get<ffi::AnyBuffer>(k).value();
    ffi::Error e = check(dj_io::OUT_FIELDS[k], b->element_type(), b->element_count(), "output");
    if (e.failure()) return e;
  }
  return ffi::Error::Success();
}

ffi::Error read_attrs(ffi::Dictionary attrs, dj_io::Attrs& at) {
#define DJ_READ(name)                                                                      \
  {                                                                                        \
    auto v = attrs.get<int64_t>(#name);                                                    \
    if (!v.has_value())                                                                    \
      return ffi::Error::InvalidArgument("dem_jax native step: attribute '" #name "' missing"); \
    at.name = *v;                                                                          \
  }
  DJ_ATTRS(DJ_READ)
#undef DJ_READ
  if (attrs.size() != sizeof(dj_io::Attrs) / sizeof(int64_t))
    return ffi::Error::InvalidArgument("dem_jax native step: unknown attributes (interface "
                                       DJ_IO_SIGNATURE ")");
  return ffi::Error::Success();
}

#ifndef DJ_JVP  // (the forward-mode library holds the dual kernels only)
ffi::Error dispatch(ffi::RemainingArgs args, ffi::RemainingRets rets, ffi::Dictionary attrs) {
  dj_io::Attrs at;
  {
    ffi::Error e = read_attrs(attrs, at);
    if (e.failure()) return e;
  }
  if (args.size() < 1) return ffi::Error::InvalidArgument("dem_jax native step: no inputs");
  auto x = args.get<ffi::AnyBuffer>(0);
  if (!x.has_value()) return ffi::Error::InvalidArgument("bad input 0");
  const ffi::DataType real = x->element_type();
  if (real != ffi::DataType::F64 && real != ffi::DataType::F32)
    return ffi::Error::InvalidArgument("dem_jax native step: float32 or float64 only");
  ffi::Error e = check_fields(args, rets, at, real);
  if (e.failure()) return e;
  const Io io = ffi_io(args, rets);
  return real == ffi::DataType::F64 ? run<double>(io, at) : run<float>(io, at);
}
#endif

#ifdef DJ_JVP
// Forward mode (jax.jvp of the native run, dem_jax/native/__init__.py): the inputs of the
// declaration (float64), then the tangents of its real ('T') inputs in their order, each of
// the primal's shape + (NT,); the outputs, then the tangents of the real outputs likewise.
// Runs the kernel on Dual<double, NT> copies of the buffers (NT = 1..4 directions).
template <int NT>
ffi::Error run_dual(ffi::RemainingArgs args, ffi::RemainingRets rets, const dj_io::Attrs& at) {
  using D = Dual<double, NT>;
  Io io;
  std::vector<std::vector<D>> din(dj_io::IN_COUNT), dout(dj_io::OUT_COUNT);
  int r = dj_io::IN_COUNT;  // the next tangent buffer
  for (int k = 0; k < dj_io::IN_COUNT; ++k) {
    auto b = args.get<ffi::AnyBuffer>(k).value();
    const size_t n = b.element_count();
    io.n_in[k] = n;
    if (dj_io::IN_FIELDS[k].kind == 'I') {
      io.in[k] = b.untyped_data();
      continue;
    }
    const double* p = reinterpret_cast<const double*>(b.untyped_data());
    const double* tp = reinterpret_cast<const double*>(args.get<ffi::AnyBuffer>(r++).value().untyped_data());
    din[k].resize(n);
    for (size_t e = 0; e < n; ++e) {
      din[k][e].v = p[e];
      din[k][e].d = typename D::Tan{};  // (the pad lanes, NT < L: zero)
      for (int t = 0; t < NT; ++t) tan_set(din[k][e].d, t, tp[NT * e + t]);
    }
    io.in[k] = din[k].data();
  }
  for (int k = 0; k < dj_io::OUT_COUNT; ++k) {
    auto b = rets.get<ffi::AnyBuffer>(k).value();
    if (dj_io::OUT_FIELDS[k].kind == 'I') {
      io.out[k] = b->untyped_data();
      continue;
    }
    dout[k].resize(b->element_count());
    io.out[k] = dout[k].data();
  }
  ffi::Error e = run<D>(io, at);
  if (e.failure()) return e;
  r = dj_io::OUT_COUNT;
  for (int k = 0; k < dj_io::OUT_COUNT; ++k) {
    if (dj_io::OUT_FIELDS[k].kind == 'I') continue;
    double* p = reinterpret_cast<double*>(rets.get<ffi::AnyBuffer>(k).value()->untyped_data());
    double* tp = reinterpret_cast<double*>(rets.get<ffi::AnyBuffer>(r++).value()->untyped_data());
    const std::vector<D>& o = dout[k];
    for (size_t m = 0; m < o.size(); ++m) {
      p[m] = o[m].v;
      for (int t = 0; t < NT; ++t) tp[NT * m + t] = tan_get(o[m].d, t);
    }
  }
  return ffi::Error::Success();
}

ffi::Error dispatch_jvp(ffi::RemainingArgs args, ffi::RemainingRets rets, ffi::Dictionary attrs) {
  dj_io::Attrs at;
  {
    ffi::Error e = read_attrs(attrs, at);
    if (e.failure()) return e;
  }
  size_t nr_in = 0, nr_out = 0;
  for (int k = 0; k < dj_io::IN_COUNT; ++k) nr_in += dj_io::IN_FIELDS[k].kind == 'T';
  for (int k = 0; k < dj_io::OUT_COUNT; ++k) nr_out += dj_io::OUT_FIELDS[k].kind == 'T';
  if (args.size() != dj_io::IN_COUNT + nr_in || rets.size() != dj_io::OUT_COUNT + nr_out)
    return ffi::Error::InvalidArgument("dem_jax native jvp: expected the inputs and outputs "
                                       "followed by the tangents of their real fields");
  ffi::Error e = check_fields(args, rets, at, ffi::DataType::F64, nr_in, nr_out);
  if (e.failure()) return e;
  // NT from the pair table's tangent; every tangent: float64, its primal's size x NT
  const size_t npt = args.get<ffi::AnyBuffer>(dj_io::IN_PAIR_TABLE).value().element_count();
  size_t r = dj_io::IN_COUNT, rt = 0;
  for (int k = 0; k < dj_io::IN_PAIR_TABLE; ++k) rt += dj_io::IN_FIELDS[k].kind == 'T';
  const size_t NT = args.get<ffi::AnyBuffer>(dj_io::IN_COUNT + rt).value().element_count() / npt;
  for (int k = 0; k < dj_io::IN_COUNT; ++k) {
    if (dj_io::IN_FIELDS[k].kind != 'T') continue;
    auto p = args.get<ffi::AnyBuffer>(k).value();
    auto t = args.get<ffi::AnyBuffer>(r++).value();
    if (t.element_type() != ffi::DataType::F64 || t.element_count() != NT * p.element_count())
      return ffi::Error::InvalidArgument(std::string("dem_jax native jvp: the tangent of input '") +
                                         dj_io::IN_FIELDS[k].name + "' has the wrong dtype or size");
  }
  r = dj_io::OUT_COUNT;
  for (int k = 0; k < dj_io::OUT_COUNT; ++k) {
    if (dj_io::OUT_FIELDS[k].kind != 'T') continue;
    auto p = rets.get<ffi::AnyBuffer>(k).value();
    auto t = rets.get<ffi::AnyBuffer>(r++).value();
    if (t->element_type() != ffi::DataType::F64 || t->element_count() != NT * p->element_count())
      return ffi::Error::InvalidArgument(std::string("dem_jax native jvp: the tangent of output '") +
                                         dj_io::OUT_FIELDS[k].name + "' has the wrong dtype or size");
  }
  switch (NT) {
    case 1: return run_dual<1>(args, rets, at);
    case 2: return run_dual<2>(args, rets, at);
    case 3: return run_dual<3>(args, rets, at);
    case 4: return run_dual<4>(args, rets, at);
  }
  return ffi::Error::InvalidArgument("dem_jax native jvp: 1 to 4 tangent directions per call");
}
#endif

}  // namespace

#ifndef DJ_JVP
XLA_FFI_DEFINE_HANDLER_SYMBOL(DemJaxNativeSteps, dispatch,
                              ffi::Ffi::Bind().RemainingArgs().RemainingRets().Attrs());
#else
XLA_FFI_DEFINE_HANDLER_SYMBOL(DemJaxNativeStepsJvp, dispatch_jvp,
                              ffi::Ffi::Bind().RemainingArgs().RemainingRets().Attrs());
#endif

// the signature of the declaration this library was built from (checked at load)
extern "C" const char* DemJaxNativeInterface() { return DJ_IO_SIGNATURE; }
