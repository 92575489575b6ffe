#include "slipd/friction.hpp"

namespace slipd {

double Surface::peak_slip() const {
  // d mu/ds = c1 c2 exp(-c2 s) - c3 = 0  ->  s* = ln(c1 c2 / c3) / c2, clipped to (0, 1].
  if (c3 <= 0.0) return 1.0;
  const double ratio = c1 * c2 / c3;
  if (ratio <= 1.0) return 0.0;
  const double s = std::log(ratio) / c2;
  return s > 1.0 ? 1.0 : s;
}

double Surface::peak_mu() const { return mu(peak_slip()); }

}  // namespace slipd
