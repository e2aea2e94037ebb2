// granular report: placeholder (issue 6, being written).
#include "commands.hpp"

namespace granular::cli {

struct ReportOptions {};

CLI::App* add_report_command(CLI::App& app, std::shared_ptr<ReportOptions>& options) {
  options = std::make_shared<ReportOptions>();
  return app.add_subcommand("report", "(not yet written)");
}

int report_command(const ReportOptions& /*options*/) { throw UsageError("not yet written"); }

}  // namespace granular::cli
