// Between the registry and the plug-in loader: while a plug-in is being
// loaded, a second registration of a taken name is collected instead of
// thrown (the registration runs inside dlopen).
#pragma once

#include <string>
#include <vector>

namespace granular::estimators::detail {

void begin_plugin_registration();
// The names refused since begin_plugin_registration().
std::vector<std::string> end_plugin_registration();

}  // namespace granular::estimators::detail
