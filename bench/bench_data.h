#ifndef PANOLOC_BENCH_BENCH_DATA_H_
#define PANOLOC_BENCH_BENCH_DATA_H_

#include <cstdlib>
#include <filesystem>
#include <string>

// The data the benchmarks run on. The including target defines PANOLOC_SOURCE_DIR.
namespace panoloc::bench {

// The full Intel log when the data directory holds it ($PANOLOC_DATA_DIR, else
// PANOLOC_SOURCE_DIR/../shared/data), else the 60-scan excerpt in tests/data.
inline std::string IntelLogPath() {
  std::string dir = PANOLOC_SOURCE_DIR "/../shared/data";
  if (const char* env = std::getenv("PANOLOC_DATA_DIR"); env != nullptr && *env != '\0') {
    dir = env;
  }
  const std::filesystem::path full = std::filesystem::path(dir) / "radish/intel-corrected.log.gz";
  if (std::filesystem::exists(full)) return full.string();
  return PANOLOC_SOURCE_DIR "/tests/data/intel-excerpt.log.gz";
}

}  // namespace panoloc::bench

#endif  // PANOLOC_BENCH_BENCH_DATA_H_
