#include "flawforge/util/progress.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace flawforge {
namespace {

std::string Capture(bool tty, int64_t total, int64_t add) {
  char* buf = nullptr;
  size_t len = 0;
  std::FILE* f = open_memstream(&buf, &len);
  {
    Progress p("samples", total, f, tty ? 1 : 0, 1000.0);
    p.Add(add);
  }
  std::fclose(f);
  std::string s(buf, len);
  free(buf);
  return s;
}

TEST(Progress, PlainModePrintsOneFinalLine) {
  const std::string s = Capture(false, 10, 10);
  EXPECT_EQ(s.find('\r'), std::string::npos);
  EXPECT_NE(s.find("samples: 10/10 (100.0%)"), std::string::npos) << s;
  EXPECT_EQ(std::count(s.begin(), s.end(), '\n'), 1);
}

TEST(Progress, TtyModeDrawsABar) {
  const std::string s = Capture(true, 4, 2);
  EXPECT_NE(s.find('\r'), std::string::npos);
  EXPECT_NE(s.find("[###############...............]"), std::string::npos) << s;
  EXPECT_NE(s.find("ETA"), std::string::npos);
}

TEST(Progress, FormatDuration) {
  EXPECT_EQ(Progress::FormatDuration(5), "5s");
  EXPECT_EQ(Progress::FormatDuration(185), "3m05s");
  EXPECT_EQ(Progress::FormatDuration(3720), "1h02m");
  EXPECT_EQ(Progress::FormatDuration(-1), "?");
}

}  // namespace
}  // namespace flawforge
