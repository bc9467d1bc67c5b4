// SPDX-License-Identifier: MIT
#include "formats/obj_mesh.h"
#include "test_files.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>

namespace skinffd::formats {
namespace {

// A fresh folder per test, removed afterwards.
class ObjMeshTest : public testing::TempDirTest {
 protected:

};

TEST_F(ObjMeshTest, ReadsOnlyVertexLines) {
  const std::string path = Write("mesh.obj",
                                 "# comment\r\n"
                                 "o thing\n"
                                 "v 1 2 3\n"
                                 "vt 0.5 0.5\n"
                                 "vn 0 0 1\n"
                                 "  v\t-1.5e2  +2 0.25 1.0\r\n"  // leading blanks, tab, '+', a w
                                 "f 1 2 1\n"
                                 "v 4 5 6 0.1 0.2 0.3");  // vertex colours, no final newline
  std::vector<double> positions;
  ASSERT_TRUE(ReadObjPositions(path, &positions).ok());
  EXPECT_EQ(positions, (std::vector<double>{1, 2, 3, -150, 2, 0.25, 4, 5, 6}));
}

TEST_F(ObjMeshTest, ReadsTwistArmExample) {
  std::vector<double> positions;
  const Status status =
      ReadObjPositions(std::string(SKINFFD_SHARED_DATA) + "/twist-arm/twist_015.obj", &positions);
  ASSERT_TRUE(status.ok()) << status.message();
  ASSERT_EQ(positions.size(), 3u * 2440);
  // The file's first two lines: "v 0.2500000 0.0000000 0.0000000" and
  // "v 0.2469221 0.0000000 0.0391086".
  EXPECT_DOUBLE_EQ(positions[0], 0.25);
  EXPECT_DOUBLE_EQ(positions[5], 0.0391086);
}

TEST_F(ObjMeshTest, MalformedVertexLineNamesFileAndLine) {
  const std::string path = Write("bad.obj", "v 1 2 3\n# ok\nv 1 x 3\n");
  std::vector<double> positions{42};
  const Status status = ReadObjPositions(path, &positions);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find(path + ":3:"), std::string::npos) << status.message();
  EXPECT_NE(status.message().find("expected 3 numbers"), std::string::npos);
  EXPECT_EQ(positions, std::vector<double>{42});  // untouched on failure
}

TEST_F(ObjMeshTest, TooFewNumbersIsAnError) {
  std::vector<double> positions;
  const Status status = ReadObjPositions(Write("short.obj", "v 1 2\n"), &positions);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("short.obj:1:"), std::string::npos) << status.message();
}

TEST_F(ObjMeshTest, NonFiniteCoordinateIsAnError) {
  for (const char* text : {"v 1 nan 3\n", "v inf 0 0\n", "v 1 2 1e999\n"}) {
    std::vector<double> positions;
    const Status status = ReadObjPositions(Write("nan.obj", text), &positions);
    EXPECT_FALSE(status.ok()) << text;
    EXPECT_NE(status.message().find("nan.obj:1:"), std::string::npos) << status.message();
  }
}

// Beyond the rig file's limit of 1e8 a coordinate is refused where it is
// read (the fit had run to its end first); the limit itself is accepted.
TEST_F(ObjMeshTest, CoordinateBeyondTheRigLimitIsAnError) {
  std::vector<double> positions;
  ASSERT_TRUE(ReadObjPositions(Write("edge.obj", "v 1e8 -1e8 0\n"), &positions).ok());
  for (const char* text : {"v 0 0 0\nv 1e30 0 0\n", "v 0 0 0\nv 0 -100000001 0\n"}) {
    const Status status = ReadObjPositions(Write("huge.obj", text), &positions);
    ASSERT_FALSE(status.ok()) << text;
    EXPECT_NE(status.message().find("huge.obj:2:"), std::string::npos) << status.message();
    EXPECT_NE(status.message().find("beyond +-1e8"), std::string::npos) << status.message();
  }
}

TEST_F(ObjMeshTest, MissingFileNamesIt) {
  std::vector<double> positions;
  const Status status = ReadObjPositions((dir_ / "absent.obj").string(), &positions);
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("absent.obj"), std::string::npos);
}

TEST_F(ObjMeshTest, FormatsCommentVerticesAndOneBasedFaces) {
  const std::vector<double> positions{0, 0, 0, 1, 0, 0, 0, 1.5, 0};
  const std::vector<uint32_t> triangles{0, 1, 2};
  EXPECT_EQ(FormatObj(positions, triangles, "two\nlines"),
            "# two\n# lines\nv 0 0 0\nv 1 0 0\nv 0 1.5 0\nf 1 2 3\n");
  EXPECT_EQ(FormatObj(positions, {}, ""), "v 0 0 0\nv 1 0 0\nv 0 1.5 0\n");
}

// Normals: one `vn` per vertex after the `v` lines, faces naming each
// vertex's own normal (`f v//vn`, both 1-based).
TEST_F(ObjMeshTest, FormatsNormalsAndFacesThatNameThem) {
  const std::vector<double> positions{0, 0, 0, 1, 0, 0, 0, 1.5, 0};
  const std::vector<float> normals{0, 0, 1, 0.6f, 0, 0.8f, 0, -1, 0};
  EXPECT_EQ(FormatObj(positions, std::vector<uint32_t>{0, 1, 2}, "", {}, normals),
            "v 0 0 0\nv 1 0 0\nv 0 1.5 0\nvn 0 0 1\nvn 0.600000024 0 0.800000012\nvn 0 -1 0\nf 1//1 2//2 3//3\n");
  const std::string path = (dir_ / "normals.obj").string();
  const Status short_normals = WriteObj(path, positions, {}, "", {}, std::span<const float>(normals).first(6));
  ASSERT_FALSE(short_normals.ok());
  EXPECT_NE(short_normals.message().find("2 normals for 3 vertices"), std::string::npos) << short_normals.message();
  std::vector<double> back;  // the reader skips `vn`: positions only
  ASSERT_TRUE(WriteObj(path, positions, std::vector<uint32_t>{0, 1, 2}, "", {}, normals).ok());
  ASSERT_TRUE(ReadObjPositions(path, &back).ok());
  EXPECT_EQ(back, positions);
}

TEST_F(ObjMeshTest, WriteThenReadRoundTripsFloatPrecision) {
  const std::vector<double> positions{0.1f, -1234.5678f, 3.0e-7f, 1.0 / 3.0, 2, 1e6};
  const std::string path = (dir_ / "out.obj").string();
  ASSERT_TRUE(WriteObj(path, positions, std::vector<uint32_t>{0, 1, 1}, "round trip").ok());
  std::vector<double> back;
  ASSERT_TRUE(ReadObjPositions(path, &back).ok());
  ASSERT_EQ(back.size(), positions.size());
  for (size_t i = 0; i < back.size(); ++i)
    EXPECT_EQ(static_cast<float>(back[i]), static_cast<float>(positions[i])) << i;
}

TEST_F(ObjMeshTest, WriteRejectsInconsistentInput) {
  const std::string path = (dir_ / "out.obj").string();
  const std::vector<double> positions{0, 0, 0, 1, 0, 0};
  EXPECT_FALSE(WriteObj(path, std::vector<double>{1, 2}, {}, "").ok());
  EXPECT_FALSE(WriteObj(path, positions, std::vector<uint32_t>{0, 1}, "").ok());
  const Status status = WriteObj(path, positions, std::vector<uint32_t>{0, 1, 2}, "");
  ASSERT_FALSE(status.ok());
  EXPECT_NE(status.message().find("out of range"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(path));
}

}  // namespace
}  // namespace skinffd::formats
