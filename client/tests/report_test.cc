#include "vo/client/report.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <string>

#include "test_support.h"
#include "vo/client/json.h"

namespace vo::client {
namespace {

using ::testing::HasSubstr;

TEST(JsonObject, WritesTypesInInsertionOrder) {
  JsonObject json;
  json.AddInt("frames", 30)
      .AddDouble("x", 0.1)
      .AddDouble("big", 1e21)
      .AddDouble("small", 1.5e-7)
      .AddDouble("whole", 250.0)
      .AddDouble("minus_zero", -0.0)
      .AddDouble("nan", std::nan(""))
      .AddDouble("inf", std::numeric_limits<double>::infinity())
      .AddOptionalDouble("set", 2.5)
      .AddOptionalDouble("unset", std::nullopt)
      .AddRounded("ms", 11.23456, 3)
      .AddString("path", "a \"b\"\\c\n\x01")
      .AddBool("ok", true)
      .AddNull("none");
  EXPECT_EQ(json.ToString(),
            "{\"frames\": 30, \"x\": 0.1, \"big\": 1e+21, \"small\": 1.5e-07, "
            "\"whole\": 250, \"minus_zero\": 0, \"nan\": null, \"inf\": null, "
            "\"set\": 2.5, \"unset\": null, \"ms\": 11.235, "
            "\"path\": \"a \\\"b\\\"\\\\c\\n\\u0001\", \"ok\": true, \"none\": "
            "null}");
}

TEST(JsonObject, EmptyObject) { EXPECT_EQ(JsonObject().ToString(), "{}"); }

TEST(JsonNumber, ShortestRoundTrip) {
  EXPECT_EQ(JsonNumber(1.0 / 3.0), "0.3333333333333333");
  EXPECT_EQ(std::stod(JsonNumber(1.0 / 3.0)), 1.0 / 3.0);
  EXPECT_EQ(JsonNumber(-2.0), "-2");
}

EvaluationResult KnownEvaluation() {
  EvaluationResult e;
  e.num_frames = 30;
  e.num_segments = 12;
  e.t_err_pct = 1.25;
  e.r_err_deg_per_m = 0.0125;
  e.ate_rmse_m = 0.5;
  e.ate_aligned_rmse_m = 0.25;
  e.final_err_m = 0.75;
  return e;
}

RunReport KnownReport() {
  RunReport report;
  report.num_frames = 30;
  report.num_lost_frames = 1;
  report.median_track_ms = 10.1234;
  report.median_decode_ms = 7.25;
  report.fps = 51.51515;
  report.wall_time_s = 0.58;
  report.evaluation = KnownEvaluation();
  report.segment_lengths_m = {5, 10, 15, 20};
  return report;
}

TEST(RunReportJson, ExactTextWithScore) {
  EXPECT_EQ(RunReportJson(KnownReport()).ToString(),
            "{\"frames\": 30, \"lost_frames\": 1, \"median_ms_per_frame\": 10.123, "
            "\"median_decode_ms\": 7.25, \"fps\": 51.515, \"segments\": 12, "
            "\"t_err_pct\": 1.25, \"r_err_deg_per_m\": 0.0125, \"ate_rmse_m\": 0.5, "
            "\"ate_aligned_rmse_m\": 0.25, \"final_err_m\": 0.75}");
}

TEST(RunReportJson, NullErrorsWhenNoSegments) {
  RunReport report = KnownReport();
  report.evaluation->num_segments = 0;
  report.evaluation->t_err_pct.reset();
  report.evaluation->r_err_deg_per_m.reset();
  EXPECT_EQ(RunReportJson(report).ToString(),
            "{\"frames\": 30, \"lost_frames\": 1, \"median_ms_per_frame\": 10.123, "
            "\"median_decode_ms\": 7.25, \"fps\": 51.515, \"segments\": 0, "
            "\"t_err_pct\": null, \"r_err_deg_per_m\": null, \"ate_rmse_m\": 0.5, "
            "\"ate_aligned_rmse_m\": 0.25, \"final_err_m\": 0.75}");
}

TEST(RunReportJson, NoScoreKeysWithoutGroundTruth) {
  RunReport report = KnownReport();
  report.evaluation.reset();
  EXPECT_EQ(RunReportJson(report).ToString(),
            "{\"frames\": 30, \"lost_frames\": 1, \"median_ms_per_frame\": 10.123, "
            "\"median_decode_ms\": 7.25, \"fps\": 51.515}");
}

TEST(FormatEvaluation, NamesTheNumbersAndTheMissingSegments) {
  EvaluationResult e = KnownEvaluation();
  const std::string text = FormatEvaluation(e, {5, 10, 15, 20});
  EXPECT_THAT(text, HasSubstr("t_err              1.2500 %\n"));
  EXPECT_THAT(text, HasSubstr("r_err              0.012500 deg/m\n"));
  EXPECT_THAT(text, HasSubstr("12 (lengths 5,10,15,20 m"));
  EXPECT_THAT(text, HasSubstr("ATE RMSE           0.5000 m\n"));
  e.num_segments = 0;
  e.t_err_pct.reset();
  e.r_err_deg_per_m.reset();
  EXPECT_THAT(FormatEvaluation(e, {100, 200}), HasSubstr("n/a"));
}

TEST(FormatRunReport, SaysWhenThereIsNoGroundTruth) {
  RunReport report = KnownReport();
  report.evaluation.reset();
  const std::string text = FormatRunReport(report);
  EXPECT_THAT(text, HasSubstr("frames             30 (1 lost)\n"));
  EXPECT_THAT(text, HasSubstr("no ground truth"));
}

TEST(StatsCsv, HeaderAndRowHaveTheSameColumns) {
  TrackResult r;
  r.timestamp_ns = 103735900;
  r.state = TrackingState::kTracking;
  r.num_features = 400;
  r.num_stereo_matches = 350;
  r.num_temporal_matches = 300;
  r.num_inliers = 280;
  r.reprojection_rmse_px = 0.41234;
  r.is_keyframe = true;
  r.timings.pyramid_ms = 0.5;
  r.timings.detect_ms = 1.0;
  r.timings.stereo_ms = 2.0;
  r.timings.temporal_ms = 3.0;
  r.timings.motion_ms = 1.5;
  r.timings.total_ms = 8.25;
  r.timings.dense_ms = 4.125;
  r.disparity_offset_px = -0.23456;
  r.radial_k1 = -0.00612345;
  const std::string row = StatsCsvRow(1, r, 7.3, 8.5);
  EXPECT_EQ(row,
            "1,103735900,tracking,400,350,300,280,0.4123,1,7.300,8.500,0.500,1.000,"
            "2.000,3.000,1.500,8.250,-0.2346,-0.006123,4.125\n");
  const std::string header = StatsCsvHeader();
  EXPECT_EQ(std::count(header.begin(), header.end(), ','), std::count(row.begin(), row.end(), ','));
  EXPECT_EQ(header.substr(0, 22), "frame,timestamp_ns,sta");
  EXPECT_EQ(header.substr(header.size() - 39), "disparity_offset_px,radial_k1,dense_ms\n");
}

TEST(FormatLengths, ShortestText) {
  EXPECT_EQ(FormatLengths({100, 200, 800}), "100,200,800");
  EXPECT_EQ(FormatLengths({2.5}), "2.5");
}

TEST(Median, OddEvenEmpty) {
  EXPECT_EQ(Median({3, 1, 2}), 2.0);
  EXPECT_EQ(Median({4, 1, 3, 2}), 2.5);
  EXPECT_EQ(Median({}), 0.0);
}

TEST(LoadGroundTruth, ExplicitPathWinsAndMustCoverEveryFrame) {
  const std::string dir = vo::testing::MakeTempDir("report");
  const std::string path = dir + "/gt.txt";
  {
    std::ofstream out(path);
    for (int i = 0; i < 3; ++i) out << "1 0 0 0 0 1 0 0 0 0 1 " << i << "\n";
  }
  absl::StatusOr<std::optional<GroundTruth>> gt =
      LoadGroundTruth(path, std::string(dir + "/other.txt"), 3);
  ASSERT_TRUE(gt.ok()) << gt.status();
  ASSERT_TRUE(gt->has_value());
  EXPECT_EQ((*gt)->path, path);
  ASSERT_EQ((*gt)->world_from_cam.size(), 3u);
  EXPECT_EQ((*gt)->world_from_cam[2].translation.z(), 2.0);

  absl::StatusOr<std::optional<GroundTruth>> too_short = LoadGroundTruth(path, {}, 4);
  ASSERT_FALSE(too_short.ok());
  EXPECT_EQ(too_short.status().code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(too_short.status().message(), HasSubstr("gt.txt' has 3 poses"));

  absl::StatusOr<std::optional<GroundTruth>> none = LoadGroundTruth("", std::nullopt, 4);
  ASSERT_TRUE(none.ok());
  EXPECT_FALSE(none->has_value());

  absl::StatusOr<std::optional<GroundTruth>> missing =
      LoadGroundTruth(dir + "/missing.txt", std::nullopt, 1);
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), absl::StatusCode::kNotFound);
}

}  // namespace
}  // namespace vo::client
