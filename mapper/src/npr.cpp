#include "mapper/npr.hpp"

#include <cmath>

namespace h3d::mapper {

template void npr_residuals<double, double>(const double*, const double*, const NprResidualWeights&,
                                            double*);
template double npr_loss<double, double>(const double*, const double*, const NprWeights&, double*,
                                         double*);
template float npr_loss<float, float>(const float*, const float*, const NprWeights&, float*,
                                      float*);

bool NprWeights::IsValid(std::string* why) const {
  auto bad = [&](const std::string& what) {
    if (why) *why = what + " must be finite and >= 0";
    return false;
  };
  auto ok = [](double v) { return std::isfinite(v) && v >= 0; };
  if (!ok(trans)) return bad("the position weight");
  if (!ok(quat)) return bad("the rotation weight");
  for (std::size_t k = 0; k < 4; ++k) {
    if (!ok(position_scale[k])) return bad("position_scale[" + std::to_string(k) + "]");
    if (!ok(limb_position[k])) return bad("limb_position[" + std::to_string(k) + "]");
    if (!ok(limb_rotation[k])) return bad("limb_rotation[" + std::to_string(k) + "]");
  }
  return true;
}

NprResidualWeights NprResidualWeights::from(const NprWeights& w, double delta_deg, bool linear) {
  NprResidualWeights r;
  r.linear = linear;
  for (std::size_t k = 0; k < 4; ++k) {
    r.position[k] = std::sqrt(w.trans * w.limb_position[k] * w.position_scale[k] / 6);
    const double b = w.quat * w.limb_rotation[k] / kNprLimbs;
    r.rotation[k] = std::sqrt(b / (linear ? 2 * delta_deg : delta_deg)) * 360 / kNprPi;
    r.loss_scale[k] = std::sqrt(b * delta_deg / 2);
  }
  r.x_per_rad = 360 / (kNprPi * delta_deg);
  return r;
}

double quaternion_angle(const double* a, const double* b) {
  // a * conj(b)
  const double w = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  const double x = b[0] * a[1] - a[0] * b[1] - (a[2] * b[3] - a[3] * b[2]);
  const double y = b[0] * a[2] - a[0] * b[2] - (a[3] * b[1] - a[1] * b[3]);
  const double z = b[0] * a[3] - a[0] * b[3] - (a[1] * b[2] - a[2] * b[1]);
  return 2 * std::atan2(std::sqrt(x * x + y * y + z * z), std::abs(w));
}

NprReport npr_report(const double* pred28, const double* target28,
                     const std::array<double, 4>& limb_length_m, const NprWeights& w) {
  double target[28];
  for (int k = 0; k < kNprLimbs; ++k) {
    const double* t = target28 + 7 * k;
    double* o = target + 7 * k;
    const double n = std::sqrt(t[3] * t[3] + t[4] * t[4] + t[5] * t[5] + t[6] * t[6]);
    for (int i = 0; i < 3; ++i) o[i] = t[i];
    for (int i = 3; i < 7; ++i) o[i] = n > 0 ? t[i] / n : t[i];
  }
  NprReport r;
  r.total = npr_loss(pred28, target, w, &r.trans, &r.quat);
  for (std::size_t k = 0; k < 4; ++k) {
    const double* p = pred28 + 7 * k;
    const double* t = target + 7 * k;
    const double dx = p[0] - t[0], dy = p[1] - t[1], dz = p[2] - t[2];
    LimbError& e = r.limbs[k];
    e.position = std::sqrt(dx * dx + dy * dy + dz * dz);
    e.position_m = e.position * limb_length_m[k];
    e.rotation_deg = quaternion_angle(t + 3, p + 3) * 180 / kNprPi;
  }
  return r;
}

void NprMean::add(const NprReport& r) {
  sum_.trans += r.trans;
  sum_.quat += r.quat;
  sum_.total += r.total;
  for (std::size_t k = 0; k < 4; ++k) {
    sum_.limbs[k].position += r.limbs[k].position;
    sum_.limbs[k].position_m += r.limbs[k].position_m;
    sum_.limbs[k].rotation_deg += r.limbs[k].rotation_deg;
  }
  ++n_;
}

NprReport NprMean::mean() const {
  NprReport m{};
  if (n_ == 0) return m;
  const double f = 1.0 / static_cast<double>(n_);
  m.trans = sum_.trans * f;
  m.quat = sum_.quat * f;
  m.total = sum_.total * f;
  for (std::size_t k = 0; k < 4; ++k) {
    m.limbs[k].position = sum_.limbs[k].position * f;
    m.limbs[k].position_m = sum_.limbs[k].position_m * f;
    m.limbs[k].rotation_deg = sum_.limbs[k].rotation_deg * f;
  }
  return m;
}

}  // namespace h3d::mapper
