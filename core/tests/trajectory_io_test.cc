#include "vo/core/trajectory_io.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "absl/strings/str_split.h"
#include "test_support.h"
#include "vo/core/kitti_sequence.h"

namespace vo {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

// Random poses with translations of up to a few hundred metres (KITTI scale)
// and timestamps in Unix time, as TUM files carry them.
Trajectory RandomTrajectory(int num_poses) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  Trajectory trajectory;
  for (int i = 0; i < num_poses; ++i) {
    StampedPose pose;
    pose.timestamp_s = 1305031102.175304 + 0.1 * i;
    const Eigen::Quaterniond q(unit(rng), unit(rng), unit(rng), unit(rng));
    pose.world_from_cam =
        Rigid3d(q.normalized(), Eigen::Vector3d(300 * unit(rng), 10 * unit(rng), 500 * unit(rng)));
    trajectory.push_back(pose);
  }
  // The identity and tiny values exercise "%.9e" at zero and near it.
  trajectory[0].world_from_cam = Rigid3d();
  trajectory[1].world_from_cam.translation = Eigen::Vector3d(1e-12, -3e-7, 0.0);
  return trajectory;
}

// |a - b| <= 1e-9 * max(1, |b|) entry by entry: relative for large values,
// absolute near zero.
void ExpectNearRelative(const Eigen::MatrixXd& a, const Eigen::MatrixXd& b) {
  ASSERT_EQ(a.rows(), b.rows());
  ASSERT_EQ(a.cols(), b.cols());
  for (int r = 0; r < a.rows(); ++r) {
    for (int c = 0; c < a.cols(); ++c) {
      EXPECT_NEAR(a(r, c), b(r, c), 1e-9 * std::max(1.0, std::abs(b(r, c))))
          << "entry (" << r << ", " << c << ")";
    }
  }
}

TEST(TrajectoryIo, KittiRoundTrip) {
  const Trajectory original = RandomTrajectory(50);
  const std::string text = FormatTrajectory(original, TrajectoryFormat::kKitti);
  const std::vector<std::string> lines = absl::StrSplit(text, '\n', absl::SkipEmpty());
  ASSERT_EQ(lines.size(), 50u);
  EXPECT_EQ(lines[0],
            "1.000000000e+00 0.000000000e+00 0.000000000e+00 0.000000000e+00 "
            "0.000000000e+00 1.000000000e+00 0.000000000e+00 0.000000000e+00 "
            "0.000000000e+00 0.000000000e+00 1.000000000e+00 0.000000000e+00");

  const absl::StatusOr<Trajectory> parsed = ParseTrajectory(text, TrajectoryFormat::kKitti);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  ASSERT_EQ(parsed->size(), original.size());
  for (size_t i = 0; i < original.size(); ++i) {
    // KITTI rows carry no time: the index stands in.
    EXPECT_EQ((*parsed)[i].timestamp_s, static_cast<double>(i));
    ExpectNearRelative((*parsed)[i].world_from_cam.ToMatrix3x4(),
                       original[i].world_from_cam.ToMatrix3x4());
  }
}

TEST(TrajectoryIo, TumRoundTrip) {
  const Trajectory original = RandomTrajectory(50);
  const std::string text = FormatTrajectory(original, TrajectoryFormat::kTum);
  const absl::StatusOr<Trajectory> parsed = ParseTrajectory(text, TrajectoryFormat::kTum);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  ASSERT_EQ(parsed->size(), original.size());
  for (size_t i = 0; i < original.size(); ++i) {
    EXPECT_NEAR((*parsed)[i].timestamp_s, original[i].timestamp_s, 1e-9 * original[i].timestamp_s);
    // Within a nanosecond, not just relatively.
    EXPECT_NEAR((*parsed)[i].timestamp_s, original[i].timestamp_s, 1e-9);
    ExpectNearRelative((*parsed)[i].world_from_cam.ToMatrix3x4(),
                       original[i].world_from_cam.ToMatrix3x4());
  }
}

TEST(TrajectoryIo, TumLineLayout) {
  StampedPose pose;
  pose.timestamp_s = 1.5;
  // 90 degrees about z: q = (w, x, y, z) = (cos 45, 0, 0, sin 45).
  pose.world_from_cam =
      Rigid3d(Eigen::Quaterniond(std::sqrt(0.5), 0, 0, std::sqrt(0.5)), Eigen::Vector3d(1, 2, 3));
  EXPECT_EQ(FormatPose(pose, TrajectoryFormat::kTum),
            "1.500000000 1.000000000e+00 2.000000000e+00 3.000000000e+00 "
            "0.000000000e+00 0.000000000e+00 7.071067812e-01 7.071067812e-01");
  const absl::StatusOr<Trajectory> parsed = ParseTrajectory(
      "2.0 1 2 3 0 0 0.7071067811865476 0.7071067811865476\n", TrajectoryFormat::kTum);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  const Eigen::Vector3d x_rotated = (*parsed)[0].world_from_cam.rotation * Eigen::Vector3d::UnitX();
  EXPECT_NEAR(x_rotated.y(), 1.0, 1e-12);
  EXPECT_DOUBLE_EQ((*parsed)[0].timestamp_s, 2.0);
}

TEST(TrajectoryIo, SkipsCommentsAndBlankLinesAndCountsThem) {
  const std::string text =
      "# produced by a test\n"
      "\n"
      "1 0 0 0 0 1 0 0 0 0 1 0\r\n"
      "   \n"
      "1 0 0 5 0 1 0 0 0 0 1 7\n";
  const absl::StatusOr<Trajectory> parsed = ParseTrajectory(text, TrajectoryFormat::kKitti);
  ASSERT_TRUE(parsed.ok()) << parsed.status();
  ASSERT_EQ(parsed->size(), 2u);
  EXPECT_EQ((*parsed)[1].world_from_cam.translation, Eigen::Vector3d(5, 0, 7));
  EXPECT_EQ((*parsed)[1].timestamp_s, 1.0);

  // Line numbers count the skipped lines too.
  const absl::StatusOr<Trajectory> bad =
      ParseTrajectory(text + "1 0 0\n", TrajectoryFormat::kKitti);
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.status().message()),
              HasSubstr("line 6: expected 12 numbers (KITTI [R | t] row), found 3"));
}

TEST(TrajectoryIo, ParseErrorsNameTheLine) {
  struct Case {
    std::string text;
    TrajectoryFormat format;
    std::string expected;
  };
  const std::string identity = "1 0 0 0 0 1 0 0 0 0 1 0\n";
  const Case cases[] = {
      {identity + "1 0 0 x 0 1 0 0 0 0 1 0\n", TrajectoryFormat::kKitti,
       "line 2: 'x' is not a number"},
      {identity + identity + "1 0 0 nan 0 1 0 0 0 0 1 0\n", TrajectoryFormat::kKitti,
       "line 3: value 4 ('nan') is not finite"},
      {identity + "1 0 0 0 0 1 0 0 0 0 1 inf\n", TrajectoryFormat::kKitti,
       "line 2: value 12 ('inf') is not finite"},
      {identity + "2 0 0 0 0 1 0 0 0 0 1 0\n", TrajectoryFormat::kKitti,
       "line 2: the 3x3 block is not a rotation"},
      {"-1 0 0 0 0 1 0 0 0 0 1 0\n", TrajectoryFormat::kKitti,
       "line 1: the 3x3 block is not a rotation"},
      {"0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0\n", TrajectoryFormat::kTum,
       "line 2: expected 8 numbers (TUM 't tx ty tz qx qy qz qw'), found 7"},
      {"0 1 2 3 0 0 0 2\n", TrajectoryFormat::kTum, "line 1: quaternion has norm 2"},
      {"0 1 2 3 0 0 0 0\n", TrajectoryFormat::kTum, "line 1: quaternion has norm 0"},
      {"0 1 NaN 3 0 0 0 1\n", TrajectoryFormat::kTum, "line 1: value 3 ('NaN') is not finite"},
  };
  for (const Case& c : cases) {
    const absl::StatusOr<Trajectory> parsed = ParseTrajectory(c.text, c.format);
    EXPECT_EQ(parsed.status().code(), absl::StatusCode::kInvalidArgument) << c.expected;
    EXPECT_THAT(std::string(parsed.status().message()), HasSubstr(c.expected));
  }
}

TEST(TrajectoryIo, AutoDetect) {
  const Trajectory original = RandomTrajectory(3);
  for (const TrajectoryFormat format : {TrajectoryFormat::kKitti, TrajectoryFormat::kTum}) {
    const absl::StatusOr<Trajectory> parsed =
        ParseTrajectoryAutoDetect("# header\n" + FormatTrajectory(original, format));
    ASSERT_TRUE(parsed.ok()) << parsed.status();
    ASSERT_EQ(parsed->size(), 3u);
    ExpectNearRelative((*parsed)[2].world_from_cam.ToMatrix3x4(),
                       original[2].world_from_cam.ToMatrix3x4());
  }
  const absl::StatusOr<Trajectory> unknown = ParseTrajectoryAutoDetect("\n1 2 3 4 5 6 7\n");
  EXPECT_EQ(unknown.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(unknown.status().message()),
              HasSubstr("line 2: cannot detect the trajectory format from 7 numbers"));
  // The first line decides: a TUM line after KITTI lines is an error.
  const absl::StatusOr<Trajectory> mixed =
      ParseTrajectoryAutoDetect("1 0 0 0 0 1 0 0 0 0 1 0\n0 1 2 3 0 0 0 1\n");
  EXPECT_THAT(std::string(mixed.status().message()), HasSubstr("line 2: expected 12"));

  const absl::StatusOr<Trajectory> empty = ParseTrajectoryAutoDetect("# nothing\n");
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->empty());
}

TEST(TrajectoryIo, WriteAndReadFile) {
  const std::string dir = testing::MakeTempDir("trajectory");
  const std::string path = dir + "/estimate.txt";
  const Trajectory original = RandomTrajectory(20);
  // Writing over an existing file replaces it.
  std::ofstream(path) << "old contents\n";
  for (const TrajectoryFormat format : {TrajectoryFormat::kKitti, TrajectoryFormat::kTum}) {
    ASSERT_TRUE(WriteTrajectory(path, original, format).ok());
    const absl::StatusOr<std::string> text = ReadFileToString(path);
    ASSERT_TRUE(text.ok());
    EXPECT_EQ(*text, FormatTrajectory(original, format));
    const absl::StatusOr<Trajectory> read = ReadTrajectory(path);
    ASSERT_TRUE(read.ok()) << read.status();
    ASSERT_EQ(read->size(), original.size());
    ExpectNearRelative(read->back().world_from_cam.ToMatrix3x4(),
                       original.back().world_from_cam.ToMatrix3x4());
  }
  // No temporary file is left behind.
  int num_files = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    ++num_files;
    EXPECT_EQ(entry.path().filename(), "estimate.txt");
  }
  EXPECT_EQ(num_files, 1);
  EXPECT_EQ(PosesOf(original).size(), original.size());
  EXPECT_EQ(PosesOf(original)[3].translation, original[3].world_from_cam.translation);
}

TEST(TrajectoryIo, WriteErrors) {
  const std::string dir = testing::MakeTempDir("trajectory");
  const Trajectory original = RandomTrajectory(3);
  const absl::Status missing_dir =
      WriteTrajectory(dir + "/no/such/folder.txt", original, TrajectoryFormat::kKitti);
  EXPECT_EQ(missing_dir.code(), absl::StatusCode::kNotFound);
  EXPECT_THAT(std::string(missing_dir.message()), HasSubstr(dir + "/no/such/folder.txt"));

  // A non-finite pose is refused and the existing file stays as it was.
  const std::string path = dir + "/keep.txt";
  ASSERT_TRUE(WriteTrajectory(path, original, TrajectoryFormat::kKitti).ok());
  Trajectory bad = original;
  bad[2].world_from_cam.translation.x() = std::numeric_limits<double>::quiet_NaN();
  const absl::Status status = WriteTrajectory(path, bad, TrajectoryFormat::kKitti);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(status.message()), HasSubstr("pose 2 is not finite"));
  const absl::StatusOr<std::string> kept = ReadFileToString(path);
  ASSERT_TRUE(kept.ok());
  EXPECT_EQ(*kept, FormatTrajectory(original, TrajectoryFormat::kKitti));

  const absl::StatusOr<Trajectory> absent = ReadTrajectory(dir + "/absent.txt");
  EXPECT_EQ(absent.status().code(), absl::StatusCode::kNotFound);
  std::ofstream(dir + "/bad.txt") << "1 0 0 0 0 1 0 0 0 0 1 0\n1 2\n";
  const absl::StatusOr<Trajectory> bad_file = ReadTrajectory(dir + "/bad.txt");
  EXPECT_EQ(bad_file.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad_file.status().message()), HasSubstr("bad.txt' line 2"));
}

TEST(TrajectoryFormat, ParseAndPrint) {
  EXPECT_EQ(*ParseTrajectoryFormat("kitti"), TrajectoryFormat::kKitti);
  EXPECT_EQ(*ParseTrajectoryFormat("TUM"), TrajectoryFormat::kTum);
  EXPECT_EQ(ToString(TrajectoryFormat::kKitti), "kitti");
  EXPECT_EQ(ToString(TrajectoryFormat::kTum), "tum");
  const absl::StatusOr<TrajectoryFormat> bad = ParseTrajectoryFormat("euroc");
  EXPECT_EQ(bad.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(std::string(bad.status().message()), HasSubstr("'euroc'"));
}

}  // namespace
}  // namespace vo
