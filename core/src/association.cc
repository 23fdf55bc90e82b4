// Association: the front end's own association from the constant-velocity
// prediction, then a list of other strategies, tried in order in one loop.
// Each runs only while it can help (the warped pass right after KLT when KLT
// kept few features; the retries while the motion is failed or weak), and
// each replaces the best association only under RetryWins.

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "stereo_odometry_impl.h"

namespace vo {
namespace {

// Descriptor matching with a velocity: a reference point's match is looked
// for within this many pixels of where the constant-velocity prediction puts
// it (both images).
constexpr float kDescriptorWindowPx = 40.f;
// Warped re-tracking runs after KLT when KLT kept fewer than this share of
// the reference's features: at speed (docs/BENCHMARKS.md gives the shares),
// rarely at 10 Hz and city speed, where running it on every frame scored
// worse on the perturbed KITTI clips.
constexpr double kWarpBelowKltShare = 0.7;
// A motion with fewer inliers than this many times min_inliers that also
// explains less than this share of the temporal matches is weak: the other
// predictions are tried as well, and the one with the most inliers is kept.
constexpr int kWeakInlierFactor = 3;
constexpr double kWeakInlierShare = 0.3;
// Predictions closer than this (metres, radians: under 2 px for a point 2 m
// away) start KLT from the same place, so only one of them is tried.
constexpr double kSamePredictionM = 0.005;
constexpr double kSamePredictionRad = 0.05 * M_PI / 180.0;
// Turn guesses tried at most (TurnGuesses returns up to this many).
constexpr int kMaxTurnGuesses = 6;

// The one rule for every strategy: an association replaces the best one when
// its motion succeeds and beats a current success (a weak one) on inliers.
bool RetryWins(const internal::MotionEstimate& retry, const internal::MotionEstimate& best) {
  return retry.success &&
         (!best.success || retry.inlier_indices.size() > best.inlier_indices.size());
}

// "a, b and c", with counts for repeated entries ("3 turn guesses").
std::string ListTried(const std::vector<std::string>& tried) {
  std::vector<std::string> items;
  for (size_t i = 0; i < tried.size();) {
    size_t j = i;
    while (j < tried.size() && tried[j] == tried[i]) ++j;
    const bool plural_es = absl::EndsWith(tried[i], "s");
    items.push_back(j - i == 1 ? tried[i]
                               : absl::StrCat(j - i, " ", tried[i], plural_es ? "es" : "s"));
    i = j;
  }
  if (items.size() == 1) return items[0];
  const std::string last = items.back();
  items.pop_back();
  return absl::StrCat(absl::StrJoin(items, ", "), " and ", last);
}

}  // namespace

bool StereoOdometry::Impl::IsWeak(const Association& a) const {
  const int inliers = static_cast<int>(a.motion.inlier_indices.size());
  return inliers < kWeakInlierFactor * options_.min_inliers &&
         inliers < kWeakInlierShare * static_cast<double>(a.obs.size());
}

void StereoOdometry::Impl::Estimate(Association* a, TrackResult* result) const {
  const auto start = std::chrono::steady_clock::now();
  if (static_cast<int>(a->obs.size()) < options_.min_inliers) {
    a->motion = internal::MotionEstimate();
    a->motion.curr_from_ref = a->curr_from_ref_guess;
    a->motion.message =
        absl::StrCat("only ", a->obs.size(), " temporal matches (need ", options_.min_inliers, ")");
  } else {
    a->motion = internal::EstimateMotion(a->obs, rig_, options_.ransac, options_.refinement,
                                         a->curr_from_ref_guess, options_.min_inliers);
  }
  result->timings.motion_ms += internal::MsSince(start);
}

internal::Association StereoOdometry::Impl::AssociateDescriptors(
    const CurrentFrame& cur, const internal::TemporalPrediction* windows,
    TrackResult* result) const {
  const auto start = std::chrono::steady_clock::now();
  Association a;
  for (const auto& [ri, ci] : internal::MatchTemporalCircular(reference_.descriptors,
                                                              cur.descriptors, options_, windows)) {
    const Feature& f = reference_.features[ri];
    if (!f.point_in_cam.allFinite()) continue;
    a.obs.push_back(
        Observe(f.point_in_cam, cur.descriptors.left_points[ci], cur.descriptors.right_points[ci]));
  }
  result->timings.temporal_ms += internal::MsSince(start);
  return a;
}

internal::Association StereoOdometry::Impl::Associate(const CurrentFrame& cur, const Prediction& p,
                                                      TrackResult* result) {
  internal::AssociationContext ctx(cur, p, result);
  ctx.klt = !UsesDescriptors();
  ctx.num_reference = static_cast<int>(reference_.features.size());
  // A reference with fewer points than a motion needs (a covered lens, a
  // blank wall) fails from any prediction: retrying would only spend phase
  // correlations and KLT passes.
  ctx.can_retry = ctx.num_reference >= options_.min_inliers;
  // Warped re-tracking needs KLT's sparse tracks (not dense depth).
  ctx.can_warp = ctx.klt && options_.temporal.warped_templates && cur.disparity.empty();
  // Standing still, the no-motion prediction is the constant-velocity one
  // and KLT would only repeat the pass it just made.
  const Rigid3d between = p.curr_from_ref * p.still_curr_from_ref.Inverse();
  ctx.still_differs = has_velocity_ && (between.translation.norm() >= kSamePredictionM ||
                                        between.AngleRad() >= kSamePredictionRad);
  // With a velocity, descriptors are searched for near where they should be.
  if (!ctx.klt && has_velocity_) {
    ctx.windows.emplace();
    ctx.windows->radius_px = kDescriptorWindowPx;
    PredictReference(p.curr_from_ref, &ctx.windows->left, &ctx.windows->right);
  }
  Association best = ctx.klt
                         ? AssociateKlt(cur, p.curr_from_ref, nullptr, result)
                         : AssociateDescriptors(cur, ctx.windows ? &*ctx.windows : nullptr, result);
  best.curr_from_ref_guess = p.curr_from_ref;
  Estimate(&best, result);
  TryStrategies(Strategies(&ctx), ctx, &best);
  result->num_temporal_matches = static_cast<int>(best.obs.size());
  return best;
}

std::vector<internal::Strategy> StereoOdometry::Impl::Strategies(
    internal::AssociationContext* ctx) {
  const CurrentFrame& cur = ctx->cur;
  const Prediction& p = ctx->prediction;
  TrackResult* result = ctx->result;
  const auto needs_retry = [this, ctx](const Association& a) {
    return ctx->can_retry && (!a.motion.success || IsWeak(a));
  };
  std::vector<internal::Strategy> strategies;
  // KLT kept few features (fast motion): re-track deformed and lost patches
  // warped by KLT's own motion.
  strategies.push_back({false, "warped templates",
                        [=](const Association& b) {
                          return ctx->can_warp && b.motion.success &&
                                 static_cast<double>(b.sources.size()) <
                                     kWarpBelowKltShare * ctx->num_reference;
                        },
                        [=, &cur](const Association& b) {
                          return AssociateWarped(cur, &b, b.motion.curr_from_ref, result);
                        },
                        [] { return std::string(); }});
  // The velocity changed more than the descriptor windows allow.
  strategies.push_back(
      {true, "matching without the constant-velocity window",
       [=](const Association& b) { return ctx->windows && needs_retry(b); },
       [=, &cur, &p](const Association&) {
         Association a = AssociateDescriptors(cur, nullptr, result);
         a.curr_from_ref_guess = p.curr_from_ref;
         return a;
       },
       [] { return std::string("matched without the constant-velocity window"); }});
  // A sudden change of motion (braking hard, a kerb, a dropped frame the
  // timestamps do not show): KLT from "no motion since the last frame".
  strategies.push_back(
      {true, "the no-motion prediction",
       [=](const Association& b) { return ctx->klt && ctx->still_differs && needs_retry(b); },
       [=, &cur, &p](const Association&) {
         return AssociateKlt(cur, p.still_curr_from_ref, nullptr, result);
       },
       [] { return std::string("tracked from the no-motion prediction"); }});
  // A sharp turn (or a turn at high frame stride) moves every far point
  // further than the pyramid reaches: KLT from the rotations that best align
  // the two images, one level deeper (a turn guess is rougher). Both are
  // computed when first needed.
  for (int k = 0; k < kMaxTurnGuesses; ++k) {
    strategies.push_back(
        {true, "turn guess",
         [=, &cur, &p](const Association& b) {
           if (!ctx->klt || !needs_retry(b)) return false;
           if (!ctx->turns) ctx->turns = TurnGuesses(cur, p.curr_from_ref);
           return k < static_cast<int>(ctx->turns->size());
         },
         [=, &cur](const Association&) {
           if (!ctx->deep) {
             const auto start = std::chrono::steady_clock::now();
             ctx->deep = BuildDeepPyramids(cur, options_.temporal.klt_pyramid_levels + 1);
             result->timings.temporal_ms += internal::MsSince(start);
           }
           return AssociateKlt(cur, (*ctx->turns)[k], &*ctx->deep, result);
         },
         [=] {
           return absl::StrFormat("tracked from turn guess %d of %d (%.1f deg)", k + 1,
                                  ctx->turns->size(), (*ctx->turns)[k].AngleRad() * 180.0 / M_PI);
         }});
  }
  // Last resort: every reference patch warped by the constant-velocity
  // prediction. At speed near patches grow faster than KLT follows.
  strategies.push_back(
      {true, "warped templates",
       [=](const Association& b) { return ctx->can_warp && has_velocity_ && needs_retry(b); },
       [=, &cur, &p](const Association&) {
         return AssociateWarped(cur, nullptr, p.curr_from_ref, result);
       },
       [] { return std::string("tracked from warped templates of the prediction"); }});
  return strategies;
}

void StereoOdometry::Impl::TryStrategies(const std::vector<internal::Strategy>& strategies,
                                         const internal::AssociationContext& ctx,
                                         Association* best) const {
  TrackResult* result = ctx.result;
  std::string why;  // what was wrong with the best when the retries began
  std::vector<std::string> tried;
  bool retry_won = false;
  for (const internal::Strategy& s : strategies) {
    if (!s.applies(*best)) continue;
    if (s.is_retry && tried.empty()) {
      why = best->motion.success
                ? absl::StrFormat("the constant-velocity one gave only %d inliers of %d matches",
                                  static_cast<int>(best->motion.inlier_indices.size()),
                                  static_cast<int>(best->obs.size()))
                : std::string("the constant-velocity one failed");
    }
    Association a = s.run(*best);
    Estimate(&a, result);
    if (s.is_retry) tried.push_back(s.tried_as);
    if (!RetryWins(a.motion, best->motion)) continue;
    *best = std::move(a);
    if (s.is_retry) {
      retry_won = true;
      result->message = absl::StrCat(s.describe(), " (", why, ")");
    }
  }
  if (!best->motion.success && !ctx.can_retry) {
    absl::StrAppend(&best->motion.message, "; the reference frame has only ", ctx.num_reference,
                    " features, so no other prediction was tried");
  } else if (!best->motion.success && !tried.empty()) {
    absl::StrAppend(&best->motion.message, " (also tried ", ListTried(tried), ")");
  } else if (!tried.empty() && !retry_won) {
    result->message =
        absl::StrCat("kept a weak motion: ", why, ", and no other prediction tracked more");
  }
}

}  // namespace vo
