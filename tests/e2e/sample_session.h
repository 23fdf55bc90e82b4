// The bundled KITTI sample (tests/data/kitti00_sample) as a session, for e2e
// tests that need real frames and a valid calibration but not a particular run.
#ifndef VO_TESTS_E2E_SAMPLE_SESSION_H_
#define VO_TESTS_E2E_SAMPLE_SESSION_H_

#include <gtest/gtest.h>

#include <string>

#include "absl/status/statusor.h"
#include "test_support.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/core/options.h"

namespace vo::e2e {

inline std::string Sample() { return vo::testing::RepoDataDir("kitti00_sample"); }

// CreateSession parameters for the sample: its calibration, default engine
// options and `label`.
inline vo::client::SessionSpec SampleSpec(const std::string& label) {
  vo::client::SequenceInputOptions options;
  options.dir = Sample();
  absl::StatusOr<vo::client::SequenceInput> input = vo::client::SequenceInput::Open(options);
  EXPECT_TRUE(input.ok()) << input.status();
  return vo::client::SessionSpecForSequence(*input, StereoOdometryOptions(), label);
}

}  // namespace vo::e2e

#endif  // VO_TESTS_E2E_SAMPLE_SESSION_H_
