// Edge codes of clipped triangles (paper Sec. 3.4): decode(encode(clip)) == clip, bit for bit.
#include <gtest/gtest.h>

#include <cstring>
#include <cmath>
#include <random>

#include "core/clip.h"
#include "core/triangle.h"

using namespace boundtree;

namespace {

bool same_bits(const Vec3& a, const Vec3& b) { return std::memcmp(&a, &b, sizeof(Vec3)) == 0; }

bool inside(const Vec3& p, const Aabb& b) {
  return p.x >= b.lo.x && p.x <= b.hi.x && p.y >= b.lo.y && p.y <= b.hi.y && p.z >= b.lo.z && p.z <= b.hi.z;
}

struct Checker {
  int sizes[10] = {0};
  int clips = 0;
  // Clips ref at (axis, s), checks both halves; returns them.
  void clip_and_check(const Vec3 tv[3], const KdRef& r, int axis, float s, KdRef& left, KdRef& right) {
    ClipPolygon poly;
    decode_polygon(tv, r.box, r.code, poly);
    for (int side = 0; side < 2; ++side) {
      Aabb box = r.box;
      if (side == 0) box.hi[axis] = s; else box.lo[axis] = s;
      ClipPolygon half;
      clip_polygon_half(tv, poly, axis, s, side == 0, box, half);
      ASSERT_GE(half.n, 2);
      ASSERT_LE(half.n, 9);
      sizes[half.n]++;
      // Labels unique.
      for (int i = 0; i < half.n; ++i)
        for (int j = i + 1; j < half.n; ++j) ASSERT_NE(half.label[i], half.label[j]);
      Aabb aabb = polygon_bounds(half);
      for (int i = 0; i < half.n; ++i) ASSERT_TRUE(inside(half.v[i], box));
      ASSERT_TRUE(aabb.lo.x >= box.lo.x && aabb.hi.x <= box.hi.x);
      uint32_t code = encode_labels(half.label, half.n);
      ClipPolygon back;
      decode_polygon(tv, aabb, code, back);
      ASSERT_EQ(back.n, half.n);
      for (int i = 0; i < half.n; ++i) {
        ASSERT_EQ(back.label[i], half.label[i]);
        ASSERT_TRUE(same_bits(back.v[i], half.v[i])) << "vertex " << i << " of a " << half.n << "-gon";
      }
      KdRef out{aabb, r.tri, code};
      if (side == 0) left = out; else right = out;
    }
    // clip_ref gives the same halves.
    KdRef l2, r2;
    clip_ref(tv, r, axis, s, l2, r2);
    ASSERT_EQ(std::memcmp(&l2, &left, sizeof(KdRef)), 0);
    ASSERT_EQ(std::memcmp(&r2, &right, sizeof(KdRef)), 0);
    ++clips;
  }
};

KdRef initial_ref(const Vec3 tv[3]) {
  Aabb b = Aabb::empty();
  for (int i = 0; i < 3; ++i) b.grow(tv[i]);
  return KdRef{b, 0, triangle_code()};
}

// Clips the triangle successively by the six faces of `box` where they straddle.
void clip_to_box(Checker& ck, const Vec3 tv[3], const Aabb& box) {
  KdRef r = initial_ref(tv);
  for (int f = 0; f < 6; ++f) {
    int k = f >> 1;
    float s = (f & 1) ? box.hi[k] : box.lo[k];
    if (!(r.box.lo[k] < s && s < r.box.hi[k])) continue;
    KdRef l, rr;
    ck.clip_and_check(tv, r, k, s, l, rr);
    if (::testing::Test::HasFatalFailure()) return;
    r = (f & 1) ? l : rr;  // keep the part inside the box
  }
}

// A triangle in a plane through the unit cube's centre, near the (1,1,1) normal, sized so
// that its edges and the cube's faces cut each other: gives every polygon size 3..9.
void ring_triangle(std::mt19937& rng, Vec3 tv[3]) {
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Vec3 c{0.5f, 0.5f, 0.5f};
  Vec3 nrm = normalize(Vec3{1 + 0.3f * u(rng), 1 + 0.3f * u(rng), 1 + 0.3f * u(rng)});
  Vec3 a = normalize(cross(nrm, Vec3{0, 0, 1})), b = cross(nrm, a);
  float rad = 0.75f + 0.3f * u(rng), ph = 3.14159f * u(rng);
  for (int i = 0; i < 3; ++i) {
    float t = ph + float(i) * 2.0944f;
    tv[i] = c + a * (rad * std::cos(t)) + b * (rad * std::sin(t));
  }
}

}  // namespace

TEST(EdgeCode, LabelRoundTripAndBitBudget) {
  uint8_t nine[9] = {0, 6, 2, 7, 4, 1, 8, 3, 5};
  uint32_t code = encode_labels(nine, 9);
  uint8_t back[9];
  ASSERT_EQ(decode_labels(code, back), 9);
  EXPECT_EQ(back[0], 8);
  EXPECT_EQ(code >> 28, 8u);
  // Cycle preserved.
  for (int j = 0; j < 9; ++j) EXPECT_EQ(back[j], nine[(6 + j) % 9]);
  // Without label 8, a cycle starting with 4 is rotated.
  uint8_t four[4] = {4, 6, 1, 7};
  code = encode_labels(four, 4);
  EXPECT_NE(code >> 28, 8u);
  ASSERT_EQ(decode_labels(code, back), 4);
  EXPECT_EQ(back[0], 6);
  EXPECT_EQ(back[3], 4);
  // Triangle code.
  ASSERT_EQ(decode_labels(triangle_code(), back), 3);
  EXPECT_EQ(back[0], 8);
  EXPECT_EQ(back[1], 6);
  EXPECT_EQ(back[2], 7);
}

TEST(EdgeCode, RandomClipsRoundTripExactly) {
  std::mt19937 rng(1234);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Checker ck;
  for (int it = 0; it < 20000; ++it) {
    Vec3 tv[3];
    for (int i = 0; i < 3; ++i) tv[i] = {u(rng), u(rng), u(rng)};
    if (triangle_is_degenerate(tv[0], tv[1], tv[2])) continue;
    float h = 0.05f + 0.6f * (u(rng) + 1.f) * 0.5f;
    Vec3 c = (tv[0] + tv[1] + tv[2]) * (1.f / 3.f);
    Aabb box{{c.x - h * (1.1f + u(rng)), c.y - h * (1.1f + u(rng)), c.z - h * (1.1f + u(rng))},
             {c.x + h * (1.1f + u(rng)), c.y + h * (1.1f + u(rng)), c.z + h * (1.1f + u(rng))}};
    clip_to_box(ck, tv, box);
    if (HasFatalFailure()) return;
    Vec3 rt[3];
    ring_triangle(rng, rt);
    clip_to_box(ck, rt, Aabb{{0.f, 0.f, 0.f}, {1.f, 1.f, 1.f}});
    if (HasFatalFailure()) return;
    // Random split sequences following random sides.
    KdRef r = initial_ref(tv);
    for (int d = 0; d < 8; ++d) {
      int k = int(rng() % 3);
      if (!(r.box.lo[k] < r.box.hi[k])) continue;
      float t = (u(rng) + 1.f) * 0.5f;
      float s = r.box.lo[k] + t * (r.box.hi[k] - r.box.lo[k]);
      if (rng() % 4 == 0) s = tv[rng() % 3][k];  // touch a vertex exactly
      if (!(r.box.lo[k] < s && s < r.box.hi[k])) continue;
      KdRef l, rr;
      ck.clip_and_check(tv, r, k, s, l, rr);
      if (HasFatalFailure()) return;
      r = (rng() & 1) ? l : rr;
    }
  }
  for (int n = 3; n <= 9; ++n) EXPECT_GT(ck.sizes[n], 0) << n << "-gons never produced";
  EXPECT_GT(ck.clips, 10000);
}

TEST(EdgeCode, AxisAlignedAndInFaceTriangles) {
  std::mt19937 rng(99);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  Checker ck;
  for (int it = 0; it < 5000; ++it) {
    Vec3 tv[3];
    int flat = int(rng() % 3);
    float z = u(rng);
    for (int i = 0; i < 3; ++i) {
      tv[i] = {u(rng), u(rng), u(rng)};
      tv[i][flat] = z;  // triangle in an axis-aligned plane
    }
    if (triangle_is_degenerate(tv[0], tv[1], tv[2])) continue;
    Aabb box{{-0.4f, -0.4f, -0.4f}, {0.4f, 0.4f, 0.4f}};
    box.lo[flat] = z;  // the triangle lies in a face of the box
    if (rng() & 1) box.hi[flat] = z;  // zero-thickness box
    clip_to_box(ck, tv, box);
    if (HasFatalFailure()) return;
  }
  EXPECT_GT(ck.clips, 1000);
}

TEST(EdgeCode, NineGonFits32Bits) {
  std::mt19937 rng(7);
  Checker ck;
  uint32_t nine_code = 0;
  for (int i = 0; i < 2000; ++i) {
    Vec3 tv[3];
    ring_triangle(rng, tv);
    KdRef r = initial_ref(tv);
    for (int f = 0; f < 6; ++f) {
      int k = f >> 1;
      float s = (f & 1) ? 1.f : 0.f;
      if (!(r.box.lo[k] < s && s < r.box.hi[k])) continue;
      KdRef l, rr;
      ck.clip_and_check(tv, r, k, s, l, rr);
      if (HasFatalFailure()) return;
      r = (f & 1) ? l : rr;
    }
    if ((r.code & 15u) == 9u) nine_code = r.code;
  }
  ASSERT_GT(ck.sizes[9], 0);
  // 9 labels: label 8 in bits [31:28], eight 3-bit labels, count 9: exactly 32 bits.
  uint8_t l[9];
  ASSERT_EQ(decode_labels(nine_code, l), 9);
  EXPECT_EQ(nine_code >> 28, 8u);
  EXPECT_EQ(encode_labels(l, 9), nine_code);
}
