// granular::io — checkpoint / restart files (HDF5; docs/format.md,
// "Checkpoints").
//
// write_checkpoint builds the file in memory and replaces PATH only when every
// write succeeded (granular/atomic_file.hpp). read_checkpoint verifies the
// stored checksum, validates the stored scene, and restores the engine through
// Engine::restore, which checks the state like a scene's initial state; the
// continuation is bit-identical to an uninterrupted run. Every failure throws
// std::runtime_error "FILE: what is wrong" (FileWriteError for the write).
#pragma once

#include <string>
#include <string_view>

#include "granular/engine.hpp"

namespace granular {

void write_checkpoint(const Engine& engine, const std::string& path);
Engine read_checkpoint(const std::string& path);
// The same reader on a file's bytes in memory; `name` prefixes the messages.
Engine read_checkpoint_image(std::string_view bytes, const std::string& name);

}  // namespace granular
