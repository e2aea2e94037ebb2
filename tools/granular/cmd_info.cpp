// granular info — what an event stream holds (scene, counts, time span,
// columns, bytes per event) and an integrity check that reads every row.
//
// A stream that cannot be opened (truncated, not HDF5, another kind of file,
// another format version, an object missing) is one error line and exit 1; a
// stream that opens but fails the integrity check prints its report, then one
// error line naming the first problem, and exits 1.
#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <string>

#include <nlohmann/json.hpp>

#include "commands.hpp"
#include "granular/stream.hpp"

namespace granular::cli {

CLI::App* add_info_command(CLI::App& app, InfoOptions& o) {
  CLI::App* cmd =
      app.add_subcommand("info",
                         "Describe an event stream (granular run --record): scene, event counts, time span,\n"
                         "columns and bytes per event, and check its integrity (every row is read).");
  cmd->add_option("FILE", o.stream, "Event stream (HDF5, docs/format.md)")->required();
  cmd->add_flag("--json", o.json, "Print one JSON object instead of the text");
  cmd->add_flag("--no-check", o.no_check,
                "Do not read every row (no integrity check; counts only if the stream is complete)");
  return cmd;
}

namespace {

// Rows of kind 4 (sleeps and wakes, rest.enabled): shown only when there are any.
void add_rest_changes(nlohmann::json& j, const StreamInfo& in) {
  if (in.rest_changes > 0) j["rest_changes"] = in.rest_changes;
}
std::string rest_changes_text(const StreamInfo& in) {
  return in.rest_changes > 0 ? format(", rest changes %llu", static_cast<unsigned long long>(in.rest_changes)) : "";
}

}  // namespace

int info_command(const InfoOptions& o) {
  StreamReader stream(o.stream);
  StreamCheck check;
  bool checked = false;
  if (!o.no_check) {
    const bool tty = isatty(STDERR_FILENO) != 0;
    const std::uint64_t total = stream.info().events;
    check = stream.verify([&](const ReplayProgress& p) {
      if (tty) {
        std::fprintf(stderr, "\rinfo: checking %llu / %llu events (%.0f%%)",
                     static_cast<unsigned long long>(p.events_done), static_cast<unsigned long long>(total),
                     total > 0 ? 100.0 * static_cast<double>(p.events_done) / static_cast<double>(total) : 100.0);
        std::fflush(stderr);
      }
    });
    if (tty && total >= (1u << 20)) std::fprintf(stderr, "\r%60s\r", "");
    checked = true;
  }
  const StreamInfo& in = stream.info();
  const double per_event = in.events > 0 ? static_cast<double>(in.file_bytes) / static_cast<double>(in.events) : 0.0;
  const double per_event_columns =
      in.events > 0 ? static_cast<double>(in.event_bytes) / static_cast<double>(in.events) : 0.0;
  const char* precision = in.precision == StreamPrecision::kFloat32 ? "float32" : "float64";

  if (o.json) {
    nlohmann::json j;
    j["file"] = in.path;
    j["complete"] = in.complete;
    j["format_version"] = std::to_string(in.version_major) + "." + std::to_string(in.version_minor);
    j["creator"] = in.creator;
    j["author"] = in.author;
    j["scene"] = in.scene.source;
    j["scene_name"] = in.scene.name;
    j["scene_text"] = in.scene.text;
    j["seed"] = in.scene.seed;
    j["grains"] = in.grains;
    j["events"] = in.events;
    if (in.counts_known) {
      j["pairs"] = in.pairs;
      j["walls"] = in.walls;
      j["sieve_reflections"] = in.sieve_reflections;
      j["sieve_escapes"] = in.sieve_escapes;
      j["injections"] = in.injections;
      add_rest_changes(j, in);
    }
    j["time_start"] = in.time_start;
    j["time_end"] = in.time_end;
    j["collisions_start"] = in.collisions_start;
    j["profile"] = in.profile;
    j["precision"] = precision;
    j["compression"] = in.compression;
    j["checksum"] = in.checksum;
    j["replay_from_columns_exact"] = in.columns_complete;
    nlohmann::json cols = nlohmann::json::array();
    for (const StreamColumn& c : in.columns) {
      cols.push_back({{"name", c.name},
                      {"type", c.type},
                      {"components", c.components},
                      {"unit", c.unit},
                      {"stored_bytes", c.stored_bytes},
                      {"bytes_per_event",
                       in.events > 0 ? static_cast<double>(c.stored_bytes) / static_cast<double>(in.events) : 0.0}});
    }
    j["columns"] = cols;
    j["file_bytes"] = in.file_bytes;
    j["bytes_per_event"] = per_event;
    j["column_bytes_per_event"] = per_event_columns;
    j["index_entries"] = in.index_entries;
    j["index_every"] = in.index_every;
    j["keyframes"] = in.keyframes;
    j["keyframe_every"] = in.keyframe_every;
    j["flush_every"] = in.flush_every;
    if (checked) {
      j["integrity"] = check.ok ? "ok" : "failed";
      j["rows_checked"] = check.rows_checked;
      j["problems"] = check.problems;
    } else {
      j["integrity"] = "not checked";
    }
    std::printf("%s\n", j.dump(2).c_str());
  } else {
    const auto line = [](const char* key, const std::string& value) {
      std::printf("%-18s %s\n", (std::string(key) + ":").c_str(), value.c_str());
    };
    const auto u64 = [](std::uint64_t v) { return std::to_string(v); };
    line("stream", in.path + (in.complete ? " (complete)"
                                          : " (incomplete: the writer was killed or is still running; "
                                            "events up to its last flush)"));
    line("format", format("granular event stream %d.%d, written by %s, author %s", in.version_major, in.version_minor,
                          in.creator.c_str(), in.author.c_str()));
    line("scene",
         in.scene.source + (in.scene.name.empty() ? "" : " (" + in.scene.name + ")") + ", seed " + u64(in.scene.seed));
    line("grains", u64(in.grains));
    std::string counts = u64(in.events);
    if (in.counts_known) {
      counts += format(" (pairs %llu, walls %llu, sieve reflections %llu, sieve escapes %llu, injections %llu%s)",
                       static_cast<unsigned long long>(in.pairs), static_cast<unsigned long long>(in.walls),
                       static_cast<unsigned long long>(in.sieve_reflections),
                       static_cast<unsigned long long>(in.sieve_escapes),
                       static_cast<unsigned long long>(in.injections), rest_changes_text(in).c_str());
    }
    line("events", counts);
    line("time span", format("%.9g .. %.9g (%.9g)", in.time_start, in.time_end, in.time_end - in.time_start));
    line("profile", format("%s, %s, deflate %d, checksums %s; replay from the columns %s", in.profile.c_str(),
                           precision, in.compression, in.checksum || in.compression > 0 ? "yes" : "no",
                           in.columns_complete ? "is exact" : "not exact: replay re-simulates"));
    std::string cols;
    for (const StreamColumn& c : in.columns) {
      cols += format("\n  %-12s %-8s %s %-22s %8.2f bytes/event", c.name.c_str(), c.type.c_str(),
                     c.components == 2 ? "x2" : "  ", c.unit.empty() ? "-" : c.unit.c_str(),
                     in.events > 0 ? static_cast<double>(c.stored_bytes) / static_cast<double>(in.events) : 0.0);
    }
    line("columns", u64(in.columns.size()) + cols);
    line("bytes per event", format("%.2f (file %llu bytes; event columns %.2f bytes/event)", per_event,
                                   static_cast<unsigned long long>(in.file_bytes), per_event_columns));
    line("index",
         format("%llu entries (every %llu events); %llu keyframes (every %llu events)",
                static_cast<unsigned long long>(in.index_entries), static_cast<unsigned long long>(in.index_every),
                static_cast<unsigned long long>(in.keyframes), static_cast<unsigned long long>(in.keyframe_every)));
    if (checked) {
      line("integrity", check.ok ? format("ok (%llu events read)", static_cast<unsigned long long>(check.rows_checked))
                                 : format("FAILED (%zu problems; the first: %s)", check.problems.size(),
                                          check.problems.empty() ? "" : check.problems.front().c_str()));
    } else {
      line("integrity", "not checked (--no-check)");
    }
  }
  std::fflush(stdout);
  if (checked && !check.ok) {
    std::fprintf(stderr, "granular info: %s\n",
                 check.problems.empty() ? "integrity check failed" : check.problems.front().c_str());
    return kExitFailure;
  }
  return kExitOk;
}

}  // namespace granular::cli
