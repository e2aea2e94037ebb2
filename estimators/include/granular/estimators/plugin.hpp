// granular estimators — plug-ins: estimators in shared libraries loaded at run
// time.
//
// A plug-in is a shared library whose .cpp files register estimators with
// GRANULAR_REGISTER_ESTIMATOR, linked against granular::estimators (the
// installed package: find_package(granular), examples/estimator_plugin/).
// Loading it (dlopen, RTLD_NOW | RTLD_LOCAL) runs those registrations, after
// which make_estimator, parse_estimator_list and read_results know the names
// exactly as they know the library's own. A library is never unloaded: the
// factories it registered stay valid for the life of the process.
//
// The `granular` command loads every --plugin FILE and every library on the
// search path GRANULAR_PLUGIN_PATH (docs/estimators.md, "Plug-ins").
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace granular::estimators {

// The environment variable of the plug-in search path: entries separated by
// ':'; a directory stands for every "*.so" file in it (in name order), a file
// for itself; empty entries are ignored.
inline constexpr const char* kPluginPathVariable = "GRANULAR_PLUGIN_PATH";

// A plug-in that cannot be used; what() is one line naming the file: it does
// not exist, the loader refused it (its message), it registered no estimator,
// or it registered a name that was already taken.
class PluginError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct Plugin {
  std::string path;                     // canonical absolute path
  std::vector<std::string> estimators;  // the names it registered
};

// Loads one plug-in and returns what it registered. Loading the same file
// again (by any path to it) returns the first load's record. Throws
// PluginError.
Plugin load_plugin(const std::string& path);

// The files named by a search path (kPluginPathVariable's syntax); throws
// PluginError naming `what` (e.g. "GRANULAR_PLUGIN_PATH") and the entry that
// does not exist or cannot be listed.
std::vector<std::string> plugin_search_path_files(const std::string& search_path, const std::string& what);

// Loads every library on the search path in the environment variable
// kPluginPathVariable (if set), then every file in `paths`, in that order.
std::vector<Plugin> load_plugins(const std::vector<std::string>& paths);

// Every plug-in loaded so far, in load order.
std::vector<Plugin> loaded_plugins();

}  // namespace granular::estimators
