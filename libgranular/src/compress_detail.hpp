// granular — the growth of init.kind = "compress" with the engine's own
// generator (so Engine(scene) and compress_state(scene) give the same state).
#pragma once

#include <vector>

#include "granular/compress.hpp"
#include "rng.hpp"

namespace granular::detail {

// Diameters drawn by the scene's rule from rng when `diameters` is null.
CompressResult compress(const Scene& scene, Rng& rng, const std::vector<double>* diameters);

}  // namespace granular::detail
