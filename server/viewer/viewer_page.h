// The built-in viewer page (server/viewer/web/index.html), embedded at build time.
#pragma once

#include <string_view>

namespace mambabev::server {

// The page's HTML, as in the repository.
std::string_view ViewerPage();

}  // namespace mambabev::server
