// Shared helpers of the mesh loaders: the whole file mapped at once, number parsing with
// std::from_chars (no iostreams per token), and error messages naming file and place.
#pragma once

#include <charconv>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <system_error>

#include "boundtree/errors.h"
#include "boundtree/mesh.h"

namespace boundtree {
namespace scene_detail {

// Read-only view of a whole file: mmap where possible (no copy), else read into memory.
class FileData {
 public:
  explicit FileData(const std::string& path);
  ~FileData();
  FileData(const FileData&) = delete;
  FileData& operator=(const FileData&) = delete;
  const char* data() const { return data_; }
  size_t size() const { return size_; }

 private:
  const char* data_ = nullptr;
  size_t size_ = 0;
  void* map_ = nullptr;
  char* heap_ = nullptr;
};

[[noreturn]] inline void fail_line(const std::string& path, uint64_t line, const std::string& why) {
  throw InvalidMeshError(path + ": line " + std::to_string(line) + ": " + why);
}
[[noreturn]] inline void fail_offset(const std::string& path, uint64_t offset, const std::string& why) {
  throw InvalidMeshError(path + ": byte offset " + std::to_string(offset) + ": " + why);
}
[[noreturn]] inline void fail(const std::string& path, const std::string& why) {
  throw InvalidMeshError(path + ": " + why);
}

inline bool is_space(char c) { return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f'; }
inline bool is_ws(char c) { return is_space(c) || c == '\n'; }

inline const char* skip_spaces(const char* p, const char* end) {
  while (p < end && is_space(*p)) ++p;
  return p;
}
inline const char* line_end(const char* p, const char* end) {
  const void* nl = std::memchr(p, '\n', size_t(end - p));
  return nl ? static_cast<const char*>(nl) : end;
}
inline const char* token_end(const char* p, const char* end) {
  while (p < end && !is_ws(*p)) ++p;
  return p;
}

// Short printable excerpt of a bad token for messages.
inline std::string excerpt(const char* p, const char* end) {
  const char* e = p;
  while (e < end && !is_ws(*e) && e - p < 24) ++e;
  if (e == p) return p < end && *p != '\n' ? std::string(1, *p) : std::string("end of line");
  return "'" + std::string(p, e) + "'";
}

// Parses a float at p (a leading '+' is allowed); returns the end, or nullptr when the token
// is not a number or is followed by something other than whitespace / `stop`.
inline const char* parse_float(const char* p, const char* end, float& out, char stop = '\0') {
  if (p < end && *p == '+') ++p;
  auto r = std::from_chars(p, end, out);
  if (r.ec == std::errc::result_out_of_range) {
    // Denormals and overflow: from_chars reports them; fall back to double for the value.
    double d = 0.0;
    auto r2 = std::from_chars(p, end, d);
    if (r2.ec == std::errc::result_out_of_range) {
      // Beyond double too, and from_chars leaves d unset: strtod on the token gives +-HUGE_VAL
      // or +-0 by its real magnitude (digits and exponent together), and infinity is then
      // rejected by the mesh check, as a value that overflows only float is.
      d = std::strtod(std::string(p, r2.ptr).c_str(), nullptr);
    } else if (r2.ec != std::errc()) {
      return nullptr;
    }
    out = float(d);
    r.ptr = r2.ptr;
  } else if (r.ec != std::errc()) {
    return nullptr;
  }
  if (r.ptr < end && !is_ws(*r.ptr) && *r.ptr != stop) return nullptr;
  return r.ptr;
}

inline const char* parse_int(const char* p, const char* end, int64_t& out, char stop = '\0') {
  if (p < end && *p == '+') ++p;
  auto r = std::from_chars(p, end, out);
  if (r.ec != std::errc()) return nullptr;
  if (r.ptr < end && !is_ws(*r.ptr) && *r.ptr != stop) return nullptr;
  return r.ptr;
}

// Line/offset bookkeeping for whitespace-separated text where records may span lines.
struct TextCursor {
  const char* p;
  const char* end;
  uint64_t line = 1;
  // Skips whitespace, newlines and '#' comments (when comments is true).
  void skip(bool comments) {
    while (p < end) {
      char c = *p;
      if (c == '\n') {
        ++line;
        ++p;
      } else if (is_space(c)) {
        ++p;
      } else if (comments && c == '#') {
        p = line_end(p, end);
      } else {
        break;
      }
    }
  }
};

// Loaders; `data` holds the whole file.
Mesh load_obj(const std::string& path, const char* data, size_t size);
Mesh load_ply(const std::string& path, const char* data, size_t size);
Mesh load_stl(const std::string& path, const char* data, size_t size);
Mesh load_off(const std::string& path, const char* data, size_t size);

// Fan-triangulates the polygon idx[0..n) into out (n >= 3).
template <class Vec, class T>
inline void fan(Vec& out, const T* idx, size_t n) {
  for (size_t k = 1; k + 1 < n; ++k) {
    out.push_back(uint32_t(idx[0]));
    out.push_back(uint32_t(idx[k]));
    out.push_back(uint32_t(idx[k + 1]));
  }
}

}  // namespace scene_detail
}  // namespace boundtree
