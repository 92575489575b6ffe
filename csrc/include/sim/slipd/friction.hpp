// Tyre-floor friction: the Burckhardt curve and floors made of patches.
#pragma once

#include <array>
#include <cmath>

namespace slipd {

// mu(s) = c1 (1 - exp(-c2 s)) - c3 s for s >= 0, odd in s.
struct Surface {
  double c1 = 1.2801;
  double c2 = 23.99;
  double c3 = 0.52;

  double mu(double s) const {
    const double a = std::abs(s);
    const double m = c1 * (1.0 - std::exp(-c2 * a)) - c3 * a;
    return s < 0.0 ? -m : m;
  }
  // Peak of the curve over s in [0, 1]: the most grip the surface can give.
  double peak_mu() const;
  // Slip at which the peak is reached.
  double peak_slip() const;
};

// Burckhardt coefficients (BRIEF section 3).
inline constexpr Surface kDryAsphalt{1.2801, 23.99, 0.52};
inline constexpr Surface kDryConcrete{1.1973, 25.168, 0.5373};
inline constexpr Surface kWetAsphalt{0.857, 33.822, 0.347};
inline constexpr Surface kSnow{0.1946, 94.129, 0.0646};
inline constexpr Surface kIce{0.05, 306.39, 0.0};

inline constexpr int kMaxPatches = 8;

// Axis-aligned rectangle of floor [x0, x1] x [y0, y1] (m) with its own surface.
struct Patch {
  double x0 = 0, x1 = 0, y0 = 0, y1 = 0;
  Surface surface{};
};

// A base surface with up to kMaxPatches patches; later patches win.
struct Floor {
  Surface base{};
  int n_patches = 0;
  std::array<Patch, kMaxPatches> patches{};

  // -1 for the base surface, else the index of the patch under (x, y).
  int index_at(double x, double y) const {
    int idx = -1;
    for (int i = 0; i < n_patches; ++i) {
      const Patch& p = patches[static_cast<std::size_t>(i)];
      if (x >= p.x0 && x <= p.x1 && y >= p.y0 && y <= p.y1) idx = i;
    }
    return idx;
  }
  const Surface& at(double x, double y) const {
    const int i = index_at(x, y);
    return i < 0 ? base : patches[static_cast<std::size_t>(i)].surface;
  }
};

}  // namespace slipd
