// Mesh loaders (every format and variant, every bad-input case) and procedural scenes.
#include <gtest/gtest.h>

#include <cstdlib>
#include <omp.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "boundtree/errors.h"
#include "boundtree/scene.h"

using namespace boundtree;

namespace {

// BOUNDTREE_SCENES (as for the Python tests), else ../shared/scenes beside the checkout.
std::string scenes_dir() {
  const char* env = std::getenv("BOUNDTREE_SCENES");
  return env && *env ? env : BOUNDTREE_SCENES_DIR;
}

// A temp file removed at the end of the test.
struct TempFile {
  std::string path;
  TempFile(const std::string& name, const std::string& content) {
    static int counter = 0;
    path = "/tmp/boundtree_test_scene_" + std::to_string(::getpid()) + "_" + std::to_string(counter++) + "_" + name;
    std::ofstream f(path, std::ios::binary);
    f.write(content.data(), std::streamsize(content.size()));
  }
  ~TempFile() { std::remove(path.c_str()); }
};

template <class T>
void put(std::string& s, T v, bool big = false) {
  char b[sizeof(T)];
  std::memcpy(b, &v, sizeof(T));
  if (big)
    for (size_t i = 0; i < sizeof(T) / 2; ++i) std::swap(b[i], b[sizeof(T) - 1 - i]);
  s.append(b, sizeof(T));
}

// Message of the InvalidMeshError thrown by load_mesh (fails the test when none is thrown).
std::string load_error(const std::string& path) {
  try {
    load_mesh(path);
  } catch (const InvalidMeshError& e) {
    return e.what();
  } catch (const std::exception& e) {
    ADD_FAILURE() << "wrong exception type: " << e.what();
    return "";
  }
  ADD_FAILURE() << "no error for " << path;
  return "";
}

std::string load_error_of(const std::string& name, const std::string& content) {
  TempFile f(name, content);
  return load_error(f.path);
}

Mesh load_text(const std::string& name, const std::string& content) {
  TempFile f(name, content);
  return load_mesh(f.path);
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

std::vector<uint32_t> tri(const Mesh& m, uint64_t t) {
  return {m.indices[3 * t], m.indices[3 * t + 1], m.indices[3 * t + 2]};
}

// The unit square's 4 vertices + 2 triangles, as a quad in each format.
const float kQuad[4][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};

}  // namespace

// ---- shared scenes ----------------------------------------------------------------------

TEST(SceneFiles, SharedScenesLoadWithIndexCounts) {
  const std::map<std::string, uint64_t> counts = {
      {"c3d_suzanne.obj", 968},          {"c3d_teapot.obj", 6320},
      {"cgal_pig.stl", 16848},           {"of_bullet.stl", 27752},
      {"cgal_armadillo.off", 52000},     {"c3d_stanford-bunny.obj", 69451},
      {"vtkdata_lucy.ply", 99970},       {"flightgear_CG-57_cruiser.ply", 180063},
      {"sh3d_scopia_japaneseMaple.ply", 198396}, {"vtkdata_turbineblade.ply", 199034},
      {"c3d_igea.ply", 268686},          {"of_motorBike.obj", 331653},
      {"of_windAroundBuildings.ply", 400020}};
  std::ifstream probe(scenes_dir() + "/INDEX.md");
  if (!probe) GTEST_SKIP() << "no shared scenes at " << scenes_dir();
  for (auto& [name, n] : counts) {
    SCOPED_TRACE(name);
    Mesh m = load_mesh(scenes_dir() + "/" + name);
    EXPECT_EQ(m.num_triangles(), n);
    MeshReport r = validate_mesh(m.view());  // indices in range, coordinates finite
    EXPECT_LT(r.degenerate, n / 100 + 1);
    EXPECT_GT(m.num_vertices(), 2u);
  }
}

// ---- OBJ --------------------------------------------------------------------------------

TEST(SceneObj, SlashFormsNegativeIndicesAndQuads) {
  Mesh m = load_text("a.obj",
                     "# comment\nmtllib x.mtl\no thing\n"
                     "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
                     "vt 0 0\nvn 0 0 1\ng group\nusemtl m\ns off\n"
                     "f 1 2 3\n"
                     "f 1/1 2/1 3/1\n"
                     "f 1//1 2//1 3//1\n"
                     "f 1/1/1 2/1/1 3/1/1\n"
                     "f -4 -3 -2\n"
                     "f 1 2 3 4\n"       // quad: 2 triangles
                     "f\t-4/1/1  -3/1/1 -2/1/1 -1/1/1\r\n"
                     "v +2 2e0 -0.5E1\n"
                     "f -1 1 2\n");
  ASSERT_EQ(m.num_vertices(), 5u);
  ASSERT_EQ(m.num_triangles(), 10u);
  for (int t = 0; t < 5; ++t) EXPECT_EQ(tri(m, t), (std::vector<uint32_t>{0, 1, 2})) << t;
  EXPECT_EQ(tri(m, 5), (std::vector<uint32_t>{0, 1, 2}));
  EXPECT_EQ(tri(m, 6), (std::vector<uint32_t>{0, 2, 3}));
  EXPECT_EQ(tri(m, 7), (std::vector<uint32_t>{0, 1, 2}));
  EXPECT_EQ(tri(m, 8), (std::vector<uint32_t>{0, 2, 3}));
  EXPECT_EQ(tri(m, 9), (std::vector<uint32_t>{4, 0, 1}));
  EXPECT_EQ(m.vertices[12], 2.f);
  EXPECT_EQ(m.vertices[13], 2.f);
  EXPECT_EQ(m.vertices[14], -5.f);
}

TEST(SceneObj, LargeFileParsedInChunksMatchesAnyThreadCount) {
  // Over 1 MiB so the loader splits it; relative indices cross chunk boundaries.
  std::string s;
  const int n = 40000;
  for (int i = 0; i < n; ++i) {
    s += "v " + std::to_string(i) + " " + std::to_string(i % 7) + ".5 1\n";
    if (i >= 2) s += (i % 2) ? "f -3 -2 -1\n" : "f " + std::to_string(i - 1) + "/1 " + std::to_string(i) + "//2 " + std::to_string(i + 1) + "\n";
  }
  ASSERT_GT(s.size(), 1u << 20);
  TempFile f("big.obj", s);
  int threads = omp_get_max_threads();
  omp_set_num_threads(1);
  Mesh one = load_mesh(f.path);
  omp_set_num_threads(std::max(threads, 3));
  Mesh many = load_mesh(f.path);
  omp_set_num_threads(threads);
  ASSERT_EQ(one.num_triangles(), uint64_t(n - 2));
  EXPECT_EQ(one.indices, many.indices);
  EXPECT_EQ(one.vertices, many.vertices);
  for (uint64_t t = 0; t < one.num_triangles(); ++t)
    ASSERT_EQ(tri(one, t), (std::vector<uint32_t>{uint32_t(t), uint32_t(t + 1), uint32_t(t + 2)})) << t;
}

TEST(SceneObj, Errors) {
  std::string e = load_error_of("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 x 0\nf 1 2 3\n");
  EXPECT_TRUE(contains(e, "line 3")) << e;
  EXPECT_TRUE(contains(e, "bad number 'x'")) << e;
  EXPECT_TRUE(contains(e, "bad.obj")) << e;
  e = load_error_of("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2 4\n");
  EXPECT_TRUE(contains(e, "line 4")) << e;
  EXPECT_TRUE(contains(e, "does not exist")) << e;
  e = load_error_of("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf -1 -2 -4\n");
  EXPECT_TRUE(contains(e, "line 4")) << e;
  e = load_error_of("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 0 1 2\n");
  EXPECT_TRUE(contains(e, "index 0")) << e;
  e = load_error_of("bad.obj", "v 0 0 0\nv 1 0 0\nv 1 1 0\nf 1 2\n");
  EXPECT_TRUE(contains(e, "line 4")) << e;
  e = load_error_of("bad.obj", "v 0 0\n");
  EXPECT_TRUE(contains(e, "fewer than 3")) << e;
  e = load_error_of("bad.obj", "v 0 0 0\nf 1 a 1\n");
  EXPECT_TRUE(contains(e, "bad vertex index 'a'")) << e;
  e = load_error_of("noface.obj", "v 0 0 0\n");
  EXPECT_TRUE(contains(e, "no triangles")) << e;
}

// ---- PLY --------------------------------------------------------------------------------

namespace {
// A PLY with a quad and a triangle, extra vertex/face properties and an extra element
// between vertices and faces, in the given format.
std::string make_ply(const std::string& format) {
  const bool big = format == "binary_big_endian";
  std::string s = "ply\nformat " + format + " 1.0\ncomment test\nobj_info x\n"
                  "element vertex 5\nproperty uchar red\nproperty double x\nproperty float nx\n"
                  "property float y\nproperty list uchar int junk\nproperty short z\n"
                  "element material 2\nproperty float k\nproperty list ushort uint ids\n"
                  "element face 2\nproperty int flags\nproperty list uchar uint vertex_indices\nproperty float q\n"
                  "element edge 1\nproperty int a\nproperty int b\n"
                  "end_header\n";
  const double v[5][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}, {2.5, -3, 7}};
  if (format == "ascii") {
    for (int i = 0; i < 5; ++i)
      s += "7 " + std::to_string(v[i][0]) + " 0.5 " + std::to_string(v[i][1]) + " 2 9 9 " + std::to_string(int(v[i][2])) + "\n";
    s += "1.5 3 1 2 3\n2 0\n";
    s += "0 4 0 1 2 3 0.25\n9 3 4 0 1 1\n";
    s += "0 1\n";
    return s;
  }
  for (int i = 0; i < 5; ++i) {
    put<uint8_t>(s, 7);
    put<double>(s, v[i][0], big);
    put<float>(s, 0.5f, big);
    put<float>(s, float(v[i][1]), big);
    put<uint8_t>(s, 2);
    put<int32_t>(s, 9, big);
    put<int32_t>(s, 9, big);
    put<int16_t>(s, int16_t(v[i][2]), big);
  }
  for (int k = 0; k < 2; ++k) {
    put<float>(s, 1.5f, big);
    put<uint16_t>(s, uint16_t(k ? 0 : 3), big);
    for (int j = 0; j < (k ? 0 : 3); ++j) put<uint32_t>(s, uint32_t(j), big);
  }
  put<int32_t>(s, 0, big);
  put<uint8_t>(s, 4);
  for (uint32_t i : {0u, 1u, 2u, 3u}) put<uint32_t>(s, i, big);
  put<float>(s, 0.25f, big);
  put<int32_t>(s, 9, big);
  put<uint8_t>(s, 3);
  for (uint32_t i : {4u, 0u, 1u}) put<uint32_t>(s, i, big);
  put<float>(s, 1.f, big);
  put<int32_t>(s, 0, big);
  put<int32_t>(s, 1, big);
  return s;
}
}  // namespace

TEST(ScenePly, AsciiLittleAndBigEndianAgree) {
  for (std::string fmt : {"ascii", "binary_little_endian", "binary_big_endian"}) {
    SCOPED_TRACE(fmt);
    Mesh m = load_text("m.ply", make_ply(fmt));
    ASSERT_EQ(m.num_vertices(), 5u);
    ASSERT_EQ(m.num_triangles(), 3u);
    EXPECT_EQ(tri(m, 0), (std::vector<uint32_t>{0, 1, 2}));
    EXPECT_EQ(tri(m, 1), (std::vector<uint32_t>{0, 2, 3}));
    EXPECT_EQ(tri(m, 2), (std::vector<uint32_t>{4, 0, 1}));
    EXPECT_EQ(m.vertices[12], 2.5f);
    EXPECT_EQ(m.vertices[13], -3.f);
    EXPECT_EQ(m.vertices[14], 7.f);
    EXPECT_EQ(m.vertices[7], 1.f);
  }
}

TEST(ScenePly, VertexIndexNameCrlfHeaderAndTristrips) {
  Mesh m = load_text("m.ply",
                     "ply\r\nformat ascii 1.0\r\nelement vertex 4\r\nproperty float x\r\nproperty float y\r\n"
                     "property float z\r\nelement face 1\r\nproperty list uchar int vertex_index\r\nend_header\r\n"
                     "0 0 0\r\n1 0 0\r\n1 1 0\r\n0 1 0\r\n3 0 1 2\r\n");
  EXPECT_EQ(m.num_triangles(), 1u);
  // A float list (texture coordinates) next to the indices, in ascii.
  m = load_text("uv.ply",
                "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
                "element face 1\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\n"
                "end_header\n0 0 0\n1 0 0\n1 1 0\n3 2 1 0 6 0.5 0.25 1 1 0 0\n");
  ASSERT_EQ(m.num_triangles(), 1u);
  EXPECT_EQ(tri(m, 0), (std::vector<uint32_t>{2, 1, 0}));
  // Strips: 0 1 2 3 4 | 3 2 2 1 (the repeated index gives a degenerate triangle that is kept).
  std::string s =
      "ply\nformat binary_little_endian 1.0\nelement vertex 5\nproperty float x\nproperty float y\nproperty float z\n"
      "element tristrips 1\nproperty list int int vertex_indices\nend_header\n";
  for (int i = 0; i < 5; ++i) {
    put<float>(s, float(i % 2));
    put<float>(s, float(i / 2));
    put<float>(s, 0.f);
  }
  const int32_t strip[] = {0, 1, 2, 3, 4, -1, 3, 2, 2, 1};
  put<int32_t>(s, 10);
  for (int32_t v : strip) put<int32_t>(s, v);
  m = load_text("strip.ply", s);
  ASSERT_EQ(m.num_triangles(), 5u);
  EXPECT_EQ(tri(m, 0), (std::vector<uint32_t>{0, 1, 2}));
  EXPECT_EQ(tri(m, 1), (std::vector<uint32_t>{2, 1, 3}));  // odd strip triangles are flipped
  EXPECT_EQ(tri(m, 2), (std::vector<uint32_t>{2, 3, 4}));
  EXPECT_EQ(tri(m, 3), (std::vector<uint32_t>{3, 2, 2}));
  EXPECT_EQ(tri(m, 4), (std::vector<uint32_t>{2, 2, 1}));
  MeshReport r = validate_mesh(m.view());
  EXPECT_EQ(r.degenerate, 2u);
  EXPECT_EQ(r.first_degenerate, 3);
}

TEST(ScenePly, Errors) {
  std::string good = make_ply("binary_little_endian");
  for (size_t cut : {good.size() - 1, good.size() - 30, good.find("end_header") + 20}) {
    std::string e = load_error_of("t.ply", good.substr(0, cut));
    EXPECT_TRUE(contains(e, "truncated binary PLY")) << e;
    EXPECT_TRUE(contains(e, "byte offset")) << e;
  }
  std::string e = load_error_of("t.ply", good.substr(0, 40));
  EXPECT_TRUE(contains(e, "end_header")) << e;
  std::string ascii = make_ply("ascii");
  std::string bad = ascii;
  bad.replace(bad.find("3 4 0 1"), 7, "3 4 0 5");
  e = load_error_of("t.ply", bad);
  EXPECT_TRUE(contains(e, "out of range")) << e;
  EXPECT_TRUE(contains(e, "line 31")) << e;
  bad = ascii;
  bad.replace(bad.find("0.5"), 3, "abc");
  e = load_error_of("t.ply", bad);
  EXPECT_TRUE(contains(e, "bad number 'abc'")) << e;
  EXPECT_TRUE(contains(e, "line 23")) << e;
  // Binary out-of-range index.
  std::string bin = good;
  size_t pos = bin.size() - 8 - 4 - 12;  // the '4' of the last face's indices
  uint32_t big = 99;
  std::memcpy(&bin[pos], &big, 4);
  e = load_error_of("t.ply", bin);
  EXPECT_TRUE(contains(e, "vertex index 99 out of range")) << e;
  e = load_error_of("t.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n");
  EXPECT_TRUE(contains(e, "x, y and z")) << e;
  e = load_error_of("t.ply", "plyx\n");
  EXPECT_TRUE(contains(e, "not a PLY")) << e;
  e = load_error_of("t.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty quad x\nend_header\n");
  EXPECT_TRUE(contains(e, "unknown property type 'quad'")) << e;
  EXPECT_TRUE(contains(e, "line 4")) << e;
}

// ---- STL --------------------------------------------------------------------------------

namespace {
std::string binary_stl(const std::string& header, int copies = 1) {
  std::string s = header;
  s.resize(80, ' ');
  put<uint32_t>(s, uint32_t(2 * copies));
  for (int c = 0; c < copies; ++c)
    for (int t : {0, 1}) {
      for (int k = 0; k < 3; ++k) put<float>(s, 0.f);
      const int ids[2][3] = {{0, 1, 2}, {0, 2, 3}};
      for (int k = 0; k < 3; ++k)
        for (int a = 0; a < 3; ++a) put<float>(s, kQuad[ids[t][k]][a]);
      put<uint16_t>(s, 0);
    }
  return s;
}
}  // namespace

TEST(SceneStl, AsciiAndBinaryAreIndexed) {
  std::string ascii = "solid quad\n";
  const int ids[2][3] = {{0, 1, 2}, {0, 2, 3}};
  for (auto& t : ids) {
    ascii += "  facet normal 0 0 1\n    outer loop\n";
    for (int k : t) ascii += "      vertex " + std::to_string(kQuad[k][0]) + " " + std::to_string(kQuad[k][1]) + " 0e0\n";
    ascii += "    endloop\n  endfacet\n";
  }
  ascii += "endsolid quad\n";
  for (auto [name, content] : std::vector<std::pair<std::string, std::string>>{
           {"ascii", ascii}, {"binary", binary_stl("binary quad")}, {"solid-header", binary_stl("solid but binary")}}) {
    SCOPED_TRACE(name);
    Mesh m = load_text("q.stl", content);
    ASSERT_EQ(m.num_triangles(), 2u);
    EXPECT_EQ(m.num_vertices(), 4u);
    EXPECT_EQ(tri(m, 0), (std::vector<uint32_t>{0, 1, 2}));
    EXPECT_EQ(tri(m, 1), (std::vector<uint32_t>{0, 2, 3}));
    EXPECT_EQ(m.vertices[6], 1.f);
  }
  // Many repeated copies still merge to 4 vertices (exercises the hash table's growth).
  Mesh m = load_text("q.stl", binary_stl("x", 5000));
  EXPECT_EQ(m.num_triangles(), 10000u);
  EXPECT_EQ(m.num_vertices(), 4u);
}

TEST(SceneStl, Errors) {
  std::string b = binary_stl("binary quad");
  std::string e = load_error_of("t.stl", b.substr(0, b.size() - 7));
  EXPECT_TRUE(contains(e, "truncated binary STL")) << e;
  EXPECT_TRUE(contains(e, "2 triangles")) << e;
  std::string sb = binary_stl("solid lie");
  e = load_error_of("t.stl", sb.substr(0, sb.size() - 7));
  EXPECT_TRUE(contains(e, "truncated binary STL")) << e;
  e = load_error_of("t.stl", "tiny");
  EXPECT_TRUE(contains(e, "truncated binary STL")) << e;
  e = load_error_of("t.stl", "solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 q 0\n");
  EXPECT_TRUE(contains(e, "line 5")) << e;
  EXPECT_TRUE(contains(e, "bad number 'q'")) << e;
  e = load_error_of("t.stl", "solid a\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nendloop\nendfacet\n");
  EXPECT_TRUE(contains(e, "1 vertices")) << e;
}

// ---- OFF --------------------------------------------------------------------------------

TEST(SceneOff, CommentsBlankLinesHeadersAndPolygons) {
  const std::string body =
      "# a comment\n\n4 2 0  # counts\n"
      "0 0 0\n# vertex comment\n1 0 0\n\n1 1 0 0 0 1\n0 1 0\n"
      "4 0 1 2 3  255 0 0\n"
      "3 3 2 1\n";
  for (std::string head : {"OFF\n", "COFF\n", "NOFF\n", "# lead\nOFF\n"}) {
    SCOPED_TRACE(head);
    Mesh m = load_text("m.off", head + body);
    ASSERT_EQ(m.num_vertices(), 4u);
    ASSERT_EQ(m.num_triangles(), 3u);
    EXPECT_EQ(tri(m, 1), (std::vector<uint32_t>{0, 2, 3}));
    EXPECT_EQ(tri(m, 2), (std::vector<uint32_t>{3, 2, 1}));
  }
  Mesh m = load_text("m.off", "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  EXPECT_EQ(m.num_triangles(), 1u);
  // Unknown extension but OFF content: recognised by its header.
  m = load_text("m.mesh", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n");
  EXPECT_EQ(m.num_triangles(), 1u);
}

TEST(SceneOff, Errors) {
  std::string e = load_error_of("t.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
  EXPECT_TRUE(contains(e, "line 6")) << e;
  EXPECT_TRUE(contains(e, "vertex index 3 out of range")) << e;
  e = load_error_of("t.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n");
  EXPECT_TRUE(contains(e, "ends after 0 of 1 faces")) << e;
  e = load_error_of("t.off", "OFF\n3 1 0\n0 0 0\n1 z 0\n0 1 0\n3 0 1 2\n");
  EXPECT_TRUE(contains(e, "line 4")) << e;
  e = load_error_of("t.off", "PFF\n");
  EXPECT_TRUE(contains(e, "not an OFF file")) << e;
  e = load_error_of("t.off", "4OFF\n");
  EXPECT_TRUE(contains(e, "3-dimensional")) << e;
}

// ---- general ----------------------------------------------------------------------------

TEST(SceneFiles, GeneralErrors) {
  std::string e = load_error("/nonexistent/dir/mesh.obj");
  EXPECT_TRUE(contains(e, "/nonexistent/dir/mesh.obj")) << e;
  EXPECT_TRUE(contains(e, "No such file")) << e;
  for (std::string ext : {"obj", "ply", "stl", "off"}) {
    e = load_error_of("empty." + ext, "");
    EXPECT_TRUE(contains(e, "empty")) << e;
  }
  e = load_error_of("m.xyz", "v 0 0 0\n");
  EXPECT_TRUE(contains(e, "unknown mesh format")) << e;
  EXPECT_TRUE(contains(e, "xyz")) << e;
  e = load_error_of("noext", "v 0 0 0\n");
  EXPECT_TRUE(contains(e, "unknown mesh format")) << e;
}

TEST(SceneFiles, NaNCoordinateFailsValidationNamingTheTriangle) {
  Mesh m = load_text("nan.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv nan 0 0\nf 1 2 3\nf 1 2 4\n");
  ASSERT_EQ(m.num_triangles(), 2u);
  EXPECT_TRUE(std::isnan(m.vertices[9]));
  try {
    validate_mesh(m.view());
    FAIL() << "no error";
  } catch (const InvalidMeshError& e) {
    EXPECT_TRUE(contains(e.what(), "triangle 1")) << e.what();
  }
}

// ---- procedural scenes ------------------------------------------------------------------

TEST(SceneGen, NamesCountsDeterminismAndFiniteness) {
  auto names = scene_names();
  ASSERT_EQ(names, (std::vector<std::string>{"terrain", "instances", "soup", "slivers"}));
  for (auto& name : names) {
    SCOPED_TRACE(name);
    for (uint64_t n : {1ull, 2ull, 3ull, 7ull, 100ull, 1001ull, 30000ull}) {
      Mesh m = make_scene(name, n, 5);
      EXPECT_EQ(m.num_triangles(), n) << n;
      MeshReport r = validate_mesh(m.view());
      EXPECT_GE(r.bounds.lo.x, -30.f);
      EXPECT_LE(r.bounds.hi.x, 130.f);
      EXPECT_GE(r.bounds.lo.z, -30.f);
      EXPECT_LE(r.bounds.hi.z, 130.f);
      if (n >= 100) EXPECT_LE(r.degenerate, n / 100) << n;
      if (n >= 1000) EXPECT_GT(r.bounds.hi.x - r.bounds.lo.x, 20.f) << n;
    }
    Mesh a = make_scene(name, 20000, 1), b = make_scene(name, 20000, 1), c = make_scene(name, 20000, 2);
    EXPECT_EQ(a.vertices, b.vertices);
    EXPECT_EQ(a.indices, b.indices);
    EXPECT_NE(a.vertices, c.vertices);
  }
}

TEST(SceneGen, IdenticalAtAnyThreadCount) {
  int threads = omp_get_max_threads();
  for (auto& name : scene_names()) {
    omp_set_num_threads(1);
    Mesh a = make_scene(name, 5000, 9);
    omp_set_num_threads(std::max(threads, 3));
    Mesh b = make_scene(name, 5000, 9);
    EXPECT_EQ(a.vertices, b.vertices) << name;
    EXPECT_EQ(a.indices, b.indices) << name;
  }
  omp_set_num_threads(1);
  Mesh a = make_animation_frame(3, 10, 20000, 4);
  omp_set_num_threads(std::max(threads, 3));
  Mesh b = make_animation_frame(3, 10, 20000, 4);
  omp_set_num_threads(threads);
  EXPECT_EQ(a.vertices, b.vertices);
}

TEST(SceneGen, BadArguments) {
  EXPECT_THROW(make_scene("nope", 10, 0), Error);
  EXPECT_THROW(make_scene("terrain", 0, 0), Error);
  EXPECT_THROW(make_animation_frame(5, 5, 1000, 0), Error);
  EXPECT_THROW(make_animation_frame(0, 0, 1000, 0), Error);
  try {
    make_scene("nope", 10, 0);
  } catch (const Error& e) {
    EXPECT_TRUE(contains(e.what(), "terrain")) << e.what();
  }
}

TEST(SceneGen, AnimationGrowsLinearlyAndLandedObjectsStay) {
  const uint64_t frames = 20, max_tris = 60000;
  std::vector<Mesh> f;
  for (uint64_t i = 0; i < frames; ++i) f.push_back(make_animation_frame(i, frames, max_tris, 3));
  EXPECT_NEAR(double(f[0].num_triangles()), 0.08 * max_tris, 0.01 * max_tris);
  EXPECT_EQ(f[frames - 1].num_triangles(), max_tris);
  for (uint64_t i = 1; i < frames; ++i) {
    EXPECT_GT(f[i].num_triangles(), f[i - 1].num_triangles());
    double expect = 0.08 + 0.92 * double(i) / double(frames - 1);
    EXPECT_NEAR(double(f[i].num_triangles()) / max_tris, expect, 0.01);
    validate_mesh(f[i].view());
  }
  // The objects of frame 0 have all landed by the middle frame; from then on they stay put.
  const Mesh& mid = f[frames / 2];
  const Mesh& last = f[frames - 1];
  uint64_t n0 = f[0].num_vertices() * 3 * 9 / 10;
  ASSERT_LE(n0, mid.vertices.size());
  for (uint64_t k = 0; k < n0; ++k) ASSERT_EQ(mid.vertices[k], last.vertices[k]) << k;
  // Something is still falling in an early frame: frame 1 differs from frame 2 on its
  // shared prefix.
  bool moved = false;
  for (uint64_t k = 0; k < f[1].vertices.size(); ++k) moved |= f[1].vertices[k] != f[2].vertices[k];
  EXPECT_TRUE(moved);
  // Objects lie on (above) the ground plane and inside a sensible box.
  MeshReport r = validate_mesh(last.view());
  EXPECT_GE(r.bounds.lo.z, -0.01f);
  EXPECT_LE(r.bounds.hi.z, 150.f);
  // Tiny budgets work.
  Mesh tiny = make_animation_frame(0, 1, 3, 0);
  EXPECT_EQ(tiny.num_triangles(), 3u);
}
