// Not a test: writes the synthetic results file used to time `granular fit`
// on many flights (docs/cli.md "granular fit", docs/fits.md "Through the
// command"):
//   build/tests/fit_bench_file /tmp/ft.h5 1e7 [SEED]
//   time build/tools/granular fit /tmp/ft.h5 --json /tmp/ft.json
// Free times: Pareto with density exponent 2.75 above 1, 30% below, 2%
// censored, 400 grains; free paths twice the free times; an energy group.
#include <cstdio>
#include <cstdlib>
#include <exception>

#include "synthetic_results.hpp"

int main(int argc, char** argv) {
  if (argc < 2 || argc > 4) {
    std::fprintf(stderr, "usage: fit_bench_file FILE [FLIGHTS (default 1e7)] [ENERGY_SEED (default 7)]\n");
    return 2;
  }
  try {
    const auto samples = static_cast<std::size_t>(argc > 2 ? std::atof(argv[2]) : 1e7);
    Writer w(argv[1]);
    write_free_times(w, make_free_times(samples, 20261213), true);
    write_energy(w, argc > 3 ? std::strtoull(argv[3], nullptr, 10) : 7);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fit_bench_file: %s\n", e.what());
    return 1;
  }
  return 0;
}
