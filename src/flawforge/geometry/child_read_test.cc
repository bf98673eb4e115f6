#include "flawforge/geometry/child_read.h"

#include <gtest/gtest.h>

#include <csignal>
#include <cstdio>
#include <iostream>
#include <string>

#include "flawforge/geometry/parts.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

TriangleMesh SmallPlate() {
  PlateOptions plate;
  plate.width_mm = 2.0;
  plate.height_mm = 2.0;
  plate.edge_length_mm = 1.0;
  return MakePlate(plate);
}

// A reader's prints stay out of the command's output (which may be JSON on
// a pipe), and what the parent had buffered is not written a second time.
TEST(ChildRead, TheReadersPrintsDoNotReachStdout) {
  ::testing::internal::CaptureStdout();
  std::printf("before ");  // buffered in the parent when it forks
  std::cout << "also ";
  const TriangleMesh mesh = ReadInChildProcess("part.step", "a test reader", "no fix", "", [] {
    std::printf("reader noise\n");
    std::fflush(stdout);
    std::cout << "more reader noise" << std::endl;
    return SmallPlate();
  });
  const std::string out = ::testing::internal::GetCapturedStdout();
  EXPECT_EQ(out, "before also ");
  EXPECT_EQ(mesh.triangles.size(), SmallPlate().triangles.size());
}

TEST(ChildRead, ACrashIsAnErrorNamingTheFile) {
  try {
    ReadInChildProcess("broken.step", "a test reader", "replace the file", "",
                       []() -> TriangleMesh {
                         std::raise(SIGSEGV);
                         return {};
                       });
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("broken.step"), std::string::npos) << e.Format();
    EXPECT_EQ(e.fix(), "replace the file");
  }
}

}  // namespace
}  // namespace flawforge::geometry
