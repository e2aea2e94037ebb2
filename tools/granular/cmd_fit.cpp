// granular fit: placeholder (issue 5, being written).
#include "commands.hpp"

namespace granular::cli {

struct FitOptions {};

CLI::App* add_fit_command(CLI::App& app, std::shared_ptr<FitOptions>& options) {
  options = std::make_shared<FitOptions>();
  return app.add_subcommand("fit", "(not yet written)");
}

int fit_command(const FitOptions& /*options*/) { throw UsageError("not yet written"); }

}  // namespace granular::cli
