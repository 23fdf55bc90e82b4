#ifndef VO_CLIENT_STREAM_SEQUENCE_H_
#define VO_CLIENT_STREAM_SEQUENCE_H_

#include <cstdint>
#include <functional>
#include <string>

#include "absl/status/statusor.h"
#include "absl/time/time.h"
#include "vo/client/grpc_conversion.h"
#include "vo/client/report.h"
#include "vo/client/sequence_input.h"
#include "vo/client/stream_client.h"
#include "vo/client/vo_service_client.h"
#include "vo/core/evaluation.h"
#include "vo/core/options.h"

namespace vo::client {

// RunSequence's counterpart over gRPC: the same inputs, report and score, with
// the frames tracked by a vo_server session instead of in process.
struct StreamSequenceOptions {
  SequenceInputOptions input;
  StereoOdometryOptions engine;
  // The server and how to reach it (TLS, bearer token).
  ChannelOptions channel;
  // As in RunSequenceOptions: this file when set, else the sequence's own.
  std::string ground_truth_path;
  EvaluationOptions evaluation;
  // Per-frame CSV with the server's decode and Track() times, written as the
  // answers arrive.
  std::string stats_csv_path;
  FrameEncoding encoding = FrameEncoding::kPng;
  int jpeg_quality = 95;
  // Load (and encode) every frame before the session is created, so that
  // reading files neither delays frames nor competes with a server on the
  // same machine; refused when the frames take more than this. 0: no preload.
  int64_t preload_max_bytes = 0;
  // Session label shown by ListSessions; empty: "vo_client stream <dir>".
  std::string label;
  // Leave the session open afterwards (for Watch / GetTrajectory).
  bool keep_session = false;
  // Deadline of the unary calls (CreateSession, CloseSession).
  absl::Duration rpc_timeout = absl::Seconds(10);
  // The first frame is sent no earlier than this (after loading and creating
  // the session), so that several clients of a benchmark start together.
  absl::Time start_at = absl::InfinitePast();
  // Window, rate and reconnects. Its on_pose is called after the answer is
  // recorded, on a gRPC thread, one call at a time.
  StreamOptions stream;
  // Called once the session exists, before the first frame is sent, with the
  // number of frames of the sequence.
  std::function<void(int num_frames)> on_start;
};

struct StreamSequenceReport {
  // Frames, lost frames, median server Track() and decode times, trajectory
  // and score, as RunSequence reports them.
  RunReport run;
  // Latencies, bytes, reconnects; its poses are every frame's answer.
  StreamResult stream;
  std::string session_id;
};

// Creates a session for the sequence, streams every frame and scores the
// answers. Bad input (sequence, ground truth, options, stats path) fails
// before the server is contacted. A stream that fails for good is its error;
// the poses answered until then have already been passed to on_pose. A frame
// the server rejects fails the sequence, as a bad frame fails RunSequence,
// with a message naming the first such frame and its file. The session is
// closed at the end unless keep_session is set, also after a failure.
absl::StatusOr<StreamSequenceReport> StreamSequence(const StreamSequenceOptions& options);

}  // namespace vo::client

#endif  // VO_CLIENT_STREAM_SEQUENCE_H_
