// granular::io — every file kind in one include: event streams (Recorder,
// StreamReader), checkpoints, results files. Link granular::io.
#pragma once

#include "granular/checkpoint.hpp"
#include "granular/io/file_kind.hpp"
#include "granular/io/results.hpp"
#include "granular/stream.hpp"
