#ifndef VO_SERVER_SRC_WEB_ASSETS_H_
#define VO_SERVER_SRC_WEB_ASSETS_H_

#include <cstddef>

#include "absl/strings/string_view.h"

namespace vo::server {

// A file of server/web/, compiled into the binary (embed_web_assets.cmake),
// so the pages need nothing from the network at run time.
struct WebAsset {
  const char* name;  // file name, e.g. "session.js"
  const char* content_type;
  const unsigned char* data;
  size_t size;
};

// Null for a name that is not one of the files.
const WebAsset* FindWebAsset(absl::string_view name);

}  // namespace vo::server

#endif  // VO_SERVER_SRC_WEB_ASSETS_H_
