#pragma once
// Internal: the small vector/quaternion algebra of humanml3d.md ("Quaternions and 6D rotations").
// Quaternions are (w, x, y, z), Hamilton product.

#include <cmath>

namespace h3d::converters::detail {

struct V3 {
  double x, y, z;
};
struct Q {
  double w, x, y, z;
};

inline V3 operator+(V3 a, V3 b) {
  return {a.x + b.x, a.y + b.y, a.z + b.z};
}
inline V3 operator-(V3 a, V3 b) {
  return {a.x - b.x, a.y - b.y, a.z - b.z};
}
inline V3 operator*(double s, V3 a) {
  return {s * a.x, s * a.y, s * a.z};
}
inline double dot(V3 a, V3 b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
inline V3 cross(V3 a, V3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(V3 a) {
  return std::sqrt(dot(a, a));
}

inline Q qmul(Q a, Q b) {
  return {
      a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z, a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
      a.w * b.y - a.x * b.z + a.y * b.w + a.z * b.x, a.w * b.z + a.x * b.y - a.y * b.x + a.z * b.w};
}
inline Q qinv(Q q) {
  return {q.w, -q.x, -q.y, -q.z};
}

/// v + 2 (w (u x v) + u x (u x v)), u the vector part (the reference's qrot).
inline V3 qrot(Q q, V3 v) {
  const V3 u{q.x, q.y, q.z};
  const V3 uv = cross(u, v);
  const V3 uuv = cross(u, uv);
  return v + 2.0 * (q.w * uv + uuv);
}

/// normalise([|a||b| + a.b, a x b]): the rotation taking direction a onto direction b.
inline Q between(V3 a, V3 b) {
  const V3 c = cross(a, b);
  const double w = std::sqrt(dot(a, a) * dot(b, b)) + dot(a, b);
  const double n = std::sqrt(w * w + dot(c, c));
  return {w / n, c.x / n, c.y / n, c.z / n};
}

/// Rotation matrix of a (not necessarily unit) quaternion, row-major, as the reference computes it.
inline void qmatrix(Q q, double m[9]) {
  const double r = q.w, i = q.x, j = q.y, k = q.z;
  const double s = 2.0 / (r * r + i * i + j * j + k * k);
  m[0] = 1 - s * (j * j + k * k);
  m[1] = s * (i * j - k * r);
  m[2] = s * (i * k + j * r);
  m[3] = s * (i * j + k * r);
  m[4] = 1 - s * (i * i + k * k);
  m[5] = s * (j * k - i * r);
  m[6] = s * (i * k - j * r);
  m[7] = s * (j * k + i * r);
  m[8] = 1 - s * (i * i + j * j);
}

inline V3 mrot(const double m[9], V3 v) {
  return {m[0] * v.x + m[1] * v.y + m[2] * v.z, m[3] * v.x + m[4] * v.y + m[5] * v.z,
          m[6] * v.x + m[7] * v.y + m[8] * v.z};
}

inline V3 load3(const double* p) {
  return {p[0], p[1], p[2]};
}
inline void store3(double* p, V3 v) {
  p[0] = v.x;
  p[1] = v.y;
  p[2] = v.z;
}

}  // namespace h3d::converters::detail
