#include "vo/client/progress.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>

namespace vo::client {
namespace {

std::string ReadBack(std::FILE* file) {
  std::rewind(file);
  std::string text;
  char buf[256];
  size_t n = 0;
  while ((n = std::fread(buf, 1, sizeof(buf), file)) > 0) text.append(buf, n);
  return text;
}

TEST(ProgressBar, FormatShowsBarCountsFpsAndEta) {
  EXPECT_EQ(ProgressBar::Format(15, 30, 10.0, "tracking"),
            "[##########..........] 15/30 frames   10.0 fps  ETA 0:02  tracking");
  EXPECT_EQ(ProgressBar::Format(0, 4500, 0.0, ""),
            "[....................]    0/4500 frames    0.0 fps  ETA --:--");
  EXPECT_EQ(ProgressBar::Format(100, 4100, 2.0, ""),
            "[....................]  100/4100 frames    2.0 fps  ETA 33:20");
}

TEST(ProgressBar, NonInteractivePrintsOneLinePerTenPercent) {
  std::FILE* file = std::tmpfile();
  ASSERT_NE(file, nullptr);
  {
    ProgressBar bar(20, /*interactive=*/false, file);
    for (int done = 1; done <= 20; ++done) bar.Update(done);
  }
  const std::string text = ReadBack(file);
  std::fclose(file);
  int lines = 0;
  for (const char c : text) lines += c == '\n';
  EXPECT_EQ(lines, 10);
  EXPECT_EQ(text.find('\r'), std::string::npos);
  EXPECT_EQ(text.substr(0, 11), "2/20 frames");
}

TEST(ProgressBar, InteractiveRedrawsInPlaceAndEndsTheLine) {
  std::FILE* file = std::tmpfile();
  ASSERT_NE(file, nullptr);
  {
    ProgressBar bar(3, /*interactive=*/true, file);
    for (int done = 1; done <= 3; ++done) bar.Update(done);
    bar.Finish();
    bar.Update(3);  // ignored after Finish.
  }
  const std::string text = ReadBack(file);
  std::fclose(file);
  EXPECT_EQ(text.front(), '\r');
  EXPECT_EQ(text.back(), '\n');
  EXPECT_NE(text.find("3/3 frames"), std::string::npos);
}

}  // namespace
}  // namespace vo::client
