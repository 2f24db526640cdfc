// load_mesh: maps the file once and dispatches to the loader of its format (magic bytes
// first, then the extension).
#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cstring>

#include "boundtree/scene.h"
#include "scene/parse_util.h"

namespace boundtree {
namespace scene_detail {

FileData::FileData(const std::string& path) {
  struct stat st;
  // Checked before open(), which blocks on a FIFO until a writer comes.
  if (::stat(path.c_str(), &st) == 0 && !S_ISREG(st.st_mode)) fail(path, "not a regular file");
  int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) fail(path, std::string("cannot open file (") + std::strerror(errno) + ")");
  if (::fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
    ::close(fd);
    fail(path, "not a regular file");
  }
  size_ = size_t(st.st_size);
  if (size_ > 0) {
    void* m = ::mmap(nullptr, size_, PROT_READ, MAP_PRIVATE, fd, 0);
    if (m != MAP_FAILED) {
      map_ = m;
      data_ = static_cast<const char*>(m);
      ::madvise(m, size_, MADV_WILLNEED);  // parsers read it all, maybe in parallel
    } else {
      heap_ = static_cast<char*>(std::malloc(size_));
      if (!heap_) {
        ::close(fd);
        fail(path, "out of memory reading the file");
      }
      size_t got = 0;
      while (got < size_) {
        ssize_t r = ::read(fd, heap_ + got, size_ - got);
        if (r <= 0) {
          std::free(heap_);
          heap_ = nullptr;
          ::close(fd);
          fail(path, "read error");
        }
        got += size_t(r);
      }
      data_ = heap_;
    }
  }
  ::close(fd);
}

FileData::~FileData() {
  if (map_) ::munmap(map_, size_);
  std::free(heap_);
}

}  // namespace scene_detail

Mesh load_mesh(const std::string& path) {
  using namespace scene_detail;
  std::string ext;
  size_t dot = path.find_last_of('.');
  size_t slash = path.find_last_of('/');
  if (dot != std::string::npos && (slash == std::string::npos || dot > slash)) ext = path.substr(dot + 1);
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return char(std::tolower(c)); });

  FileData file(path);
  const char* d = file.data();
  size_t n = file.size();
  if (n == 0) fail(path, "file is empty");

  auto starts = [&](const char* s) { return n >= std::strlen(s) && std::memcmp(d, s, std::strlen(s)) == 0; };
  Mesh mesh;
  if (ext == "obj") {
    mesh = load_obj(path, d, n);
  } else if (ext == "ply") {
    mesh = load_ply(path, d, n);
  } else if (ext == "stl") {
    mesh = load_stl(path, d, n);
  } else if (ext == "off") {
    mesh = load_off(path, d, n);
  } else if (starts("ply\n") || starts("ply\r\n")) {
    mesh = load_ply(path, d, n);
  } else if (starts("OFF") || starts("COFF") || starts("NOFF") || starts("CNOFF") || starts("STOFF")) {
    mesh = load_off(path, d, n);
  } else {
    fail(path, "unknown mesh format (extension '" + ext + "'; expected .obj, .ply, .stl or .off)");
  }
  if (mesh.num_triangles() == 0) fail(path, "file has no triangles");
  return mesh;
}

}  // namespace boundtree
