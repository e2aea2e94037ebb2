#pragma once

namespace granular {
inline constexpr const char* kVersion = "0.1.0";
}  // namespace granular
