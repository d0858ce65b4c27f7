// Relocalize end to end (issue 16): a map made by MAPPING from the even keyframes of the real
// intel excerpt (tests/data), stored in a real SQLite file behind a real loopback gRPC server;
// the odd keyframes relocalized with no prior through the client library and scored against the
// log's reference poses. The answers flagged confident must be right; the bad inputs get their
// statuses (NOT_FOUND, FAILED_PRECONDITION, INVALID_ARGUMENT, DEADLINE_EXCEEDED) or, for a scan
// with too few segments, an answer with no hypothesis, status LOST and the reason.

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/synchronization/mutex.h"
#include "core/engine.h"
#include "core/segment_extractor.h"
#include "hw/carmen_log.h"
#include "server/conversions.h"
#include "server/core_backend.h"
#include "tests/server/test_server.h"

namespace panoloc::server {
namespace {

namespace v1 = panoloc::v1;
using ::testing::HasSubstr;

constexpr double kPi = 3.141592653589793;
constexpr double kToleranceM = 0.10;
constexpr double kToleranceRad = 3.0 * kPi / 180.0;
constexpr char kMap[] = "intel";

std::string TempDb() {
  const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const std::string path = ::testing::TempDir() + "/panoloc_reloc_" + info->name() + ".db";
  for (const char* suffix : {"", "-wal", "-shm"}) std::remove((path + suffix).c_str());
  return path;
}

// The intel excerpt's map of the even keyframes, with each node's keyframe reference pose, and
// the odd keyframes as queries with theirs.
struct ExcerptMap {
  core::GraphMap map;
  std::map<core::NodeId, core::Pose2> node_reference;
  std::vector<core::Scan> queries;
  std::vector<core::Pose2> query_reference;
};

const ExcerptMap& IntelExcerpt() {
  static const ExcerptMap* made = [] {
    auto* out = new ExcerptMap;
    absl::StatusOr<hw::CarmenLog> log =
        hw::ReadCarmenLog(std::string(PANOLOC_SOURCE_DIR) + "/tests/data/intel-excerpt.log.gz");
    EXPECT_TRUE(log.ok()) << log.status();
    if (!log.ok()) return out;
    const std::vector<const hw::LaserRecord*> lasers = log->RecordsOf<hw::LaserRecord>();
    EXPECT_FALSE(lasers.empty());
    if (lasers.empty()) return out;
    core::EngineOptions options =
        core::EngineOptionsForSensor(lasers.front()->scan.sensor(), core::EngineMode::kMapping);
    options.use_odometry = false;
    options.keep_raw_scans = true;  // the stored nodes' points come from their raw scans
    absl::StatusOr<core::Engine> engine = core::Engine::Create(options);
    EXPECT_TRUE(engine.ok()) << engine.status();
    if (!engine.ok()) return out;
    for (size_t k = 0; k < lasers.size(); ++k) {
      if (k % 2 == 1) {
        out->queries.push_back(lasers[k]->scan);
        out->query_reference.push_back(lasers[k]->laser_pose);
        continue;
      }
      absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(lasers[k]->scan, {});
      EXPECT_TRUE(segments.ok()) << segments.status();
      if (!segments.ok()) continue;
      absl::StatusOr<core::PoseEstimate> e =
          engine->Process(*segments, lasers[k]->scan, std::nullopt);
      EXPECT_TRUE(e.ok()) << e.status();
      if (e.ok() && e->new_node.has_value())
        out->node_reference[*e->new_node] = lasers[k]->laser_pose;
    }
    out->map = std::move(*engine).ReleaseMap();
    return out;
  }();
  return *made;
}

// Whether a hypothesis (a pose in its node's frame) is within 10 cm / 3 degrees of the truth:
// its displacement from its node against the reference one.
bool Right(const v1::Hypothesis& h, const ExcerptMap& excerpt, const core::Pose2& truth) {
  const core::Node* node = excerpt.map.FindNode(h.node());
  const auto ref = excerpt.node_reference.find(h.node());
  if (node == nullptr || ref == excerpt.node_reference.end()) return false;
  const core::Pose2 pose(h.pose().x_m(), h.pose().y_m(), h.pose().theta_rad());
  const core::Pose2 d_est = node->pose.inverse() * pose;
  const core::Pose2 d_ref = ref->second.inverse() * truth;
  const core::Pose2 e = d_ref.inverse() * d_est;
  return e.translation().norm() <= kToleranceM && std::abs(e.phi()) <= kToleranceRad;
}

// A server without a scanner whose store holds the excerpt's map as kMap and an empty map.
class RelocalizeEndToEndTest : public ::testing::Test {
 protected:
  void SetUp() override {
    CoreBackendOptions options;
    options.db_path = TempDb();
    options.relocalization.matcher.num_threads = 2;  // as panoloc-server's --match_threads
    absl::StatusOr<std::unique_ptr<CoreBackend>> backend = CoreBackend::Create(options, nullptr);
    ASSERT_TRUE(backend.ok()) << backend.status();
    backend_ = std::move(*backend);
    const ExcerptMap& excerpt = IntelExcerpt();
    ASSERT_GT(excerpt.map.num_nodes(), 3);
    absl::StatusOr<storage::MapInfo> stored = backend_->ImportMap(kMap, excerpt.map);
    ASSERT_TRUE(stored.ok()) << stored.status();
    ASSERT_TRUE(backend_->CreateMap("empty").ok());
    server_ = std::make_unique<TestServer>(backend_.get());
    ASSERT_NE(server_->client, nullptr);
  }

  client::Client& client() { return *server_->client; }

  v1::RelocalizeRequest Request(const core::Scan& scan, const std::string& map = kMap) {
    v1::RelocalizeRequest request;
    request.set_map_name(map);
    ToProto(scan, 0, request.mutable_scan());
    return request;
  }

  std::unique_ptr<CoreBackend> backend_;
  std::unique_ptr<TestServer> server_;
};

// The odd keyframes with no prior: every answer flagged confident is right, and the verified
// search finds most of them (panoloc-eval relocalize on the same excerpt: 23 of 30 right at 1,
// 8 confident, all right).
TEST_F(RelocalizeEndToEndTest, ConfidentAnswersAreRightAgainstTheReference) {
  const ExcerptMap& excerpt = IntelExcerpt();
  ASSERT_EQ(excerpt.queries.size(), 30u);
  int right_at_1 = 0, confident = 0, confident_right = 0, verified = 0;
  for (size_t k = 0; k < excerpt.queries.size(); ++k) {
    absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(Request(excerpt.queries[k]));
    ASSERT_TRUE(r.ok()) << k << ": " << r.status();
    EXPECT_EQ(r->map_nodes(), excerpt.map.num_nodes());
    if (r->verified()) ++verified;
    if (r->hypotheses_size() == 0) {
      EXPECT_EQ(r->status(), v1::POSE_STATUS_LOST);
      EXPECT_FALSE(r->reason().empty());
      continue;
    }
    const bool right = Right(r->hypotheses(0), excerpt, excerpt.query_reference[k]);
    if (right) ++right_at_1;
    // Evidence with every hypothesis, best first by verified score.
    for (int i = 0; i < r->hypotheses_size(); ++i) {
      const v1::Hypothesis& h = r->hypotheses(i);
      ASSERT_TRUE(h.has_verification()) << k;
      EXPECT_GE(h.verification().inlier_fraction(), 0.0);
      EXPECT_LE(h.verification().inlier_fraction(), 1.0);
      EXPECT_GT(h.verification().visible_points(), 0);
      if (i > 0) {
        EXPECT_LE(h.verification().score(), r->hypotheses(i - 1).verification().score());
      }
    }
    EXPECT_DOUBLE_EQ(r->hypotheses(0).verification().relative_score(), 1.0);
    EXPECT_GE(r->confidence(), 0.0);
    EXPECT_LE(r->confidence(), 1.0);
    if (r->confident()) {
      ++confident;
      EXPECT_FALSE(r->ambiguous());
      EXPECT_TRUE(r->reason().empty()) << r->reason();
      EXPECT_TRUE(right) << "keyframe " << 2 * k + 1
                         << " confident and wrong: " << r->DebugString();
      if (right) ++confident_right;
    } else {
      EXPECT_FALSE(r->reason().empty());
    }
  }
  std::printf("intel excerpt over loopback: %d of 30 right at 1, %d confident, %d of them right\n",
              right_at_1, confident, confident_right);
  EXPECT_EQ(verified, 30);
  EXPECT_GE(right_at_1, 20);
  EXPECT_GE(confident, 5);
  EXPECT_EQ(confident_right, confident);
}

// LOCALIZE_ONLY: the engine's own map is its stored map, read from the store with the raw
// scans (the engine keeps none), so its answers are verified too.
TEST_F(RelocalizeEndToEndTest, TheEnginesMapInLocalizeOnlyIsVerified) {
  ASSERT_TRUE(client().SetMode(v1::MODE_LOCALIZE_ONLY, kMap).ok());
  const ExcerptMap& excerpt = IntelExcerpt();
  v1::RelocalizeRequest request = Request(excerpt.queries[3], "");
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(request);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->verified());
  ASSERT_GT(r->hypotheses_size(), 0);
  EXPECT_TRUE(r->hypotheses(0).has_verification());
  absl::StatusOr<v1::RelocalizeResponse> named = client().Relocalize(Request(excerpt.queries[3]));
  ASSERT_TRUE(named.ok()) << named.status();
  EXPECT_EQ(named->hypotheses(0).node(), r->hypotheses(0).node());
  EXPECT_EQ(named->confidence(), r->confidence());
}

// A relocalization in a stored map does not wait for the engine: it answers while a test holds
// the engine's lock (as the pipeline does for a whole matching step).
TEST_F(RelocalizeEndToEndTest, AStoredMapIsSearchedWithoutTheEnginesLock) {
  const ExcerptMap& excerpt = IntelExcerpt();
  absl::MutexLock hold(&backend_->engine_mutex_for_testing());
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(Request(excerpt.queries[0]));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_TRUE(r->verified());
}

TEST_F(RelocalizeEndToEndTest, UnknownAndEmptyMapsGetTheirStatuses) {
  const core::Scan& scan = IntelExcerpt().queries[0];
  absl::Status unknown = client().Relocalize(Request(scan, "nope")).status();
  EXPECT_EQ(unknown.code(), absl::StatusCode::kNotFound) << unknown;
  EXPECT_THAT(std::string(unknown.message()), HasSubstr("nope"));
  absl::Status empty = client().Relocalize(Request(scan, "empty")).status();
  EXPECT_EQ(empty.code(), absl::StatusCode::kFailedPrecondition) << empty;
  EXPECT_THAT(std::string(empty.message()), HasSubstr("no nodes"));
  // The engine's own map (BEST_MATCH without scans) is empty too.
  absl::Status engine = client().Relocalize(Request(scan, "")).status();
  EXPECT_EQ(engine.code(), absl::StatusCode::kFailedPrecondition) << engine;
  // A bad map name and no input are refused naming the field.
  v1::RelocalizeRequest bad_name = Request(scan, "bad\x01name");
  absl::Status named = client().Relocalize(bad_name).status();
  EXPECT_EQ(named.code(), absl::StatusCode::kInvalidArgument) << named;
  EXPECT_THAT(std::string(named.message()), HasSubstr("map_name"));
  v1::RelocalizeRequest none;
  none.set_map_name(kMap);
  EXPECT_EQ(client().Relocalize(none).status().code(), absl::StatusCode::kInvalidArgument);
}

// A scan with fewer than two segments cannot be relocalized: the answer says so (LOST, no
// hypothesis, the reason), it is no error of the request.
TEST_F(RelocalizeEndToEndTest, TooFewSegmentsIsALostAnswerWithTheReason) {
  core::Scan scan = IntelExcerpt().queries[0];
  // Only beams at the maximum range: nothing to extract.
  std::vector<double> ranges(scan.size(), scan.sensor().max_range_m);
  std::vector<double> angles;
  for (int u = 0; u < scan.size(); ++u) angles.push_back(scan.angle_rad(u));
  absl::StatusOr<core::Scan> open =
      core::Scan::Create(scan.sensor(), ranges, angles, {}, scan.stamp_s());
  ASSERT_TRUE(open.ok()) << open.status();
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(Request(*open));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->hypotheses_size(), 0);
  EXPECT_EQ(r->status(), v1::POSE_STATUS_LOST);
  EXPECT_FALSE(r->confident());
  EXPECT_EQ(r->confidence(), 0.0);
  EXPECT_LT(r->num_segments(), 2);
  EXPECT_THAT(r->reason(), HasSubstr("too few line segments"));
}

// Segments without the scan's samples cannot be verified: the segment matcher's hypotheses,
// never confident, and the reason says why.
TEST_F(RelocalizeEndToEndTest, SegmentsAloneAreAnsweredUnverifiedAndNeverConfident) {
  absl::StatusOr<core::SegmentScan> segments = core::ExtractSegments(IntelExcerpt().queries[0], {});
  ASSERT_TRUE(segments.ok()) << segments.status();
  v1::RelocalizeRequest request;
  request.set_map_name(kMap);
  ToProto(*segments, request.mutable_segments());
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(request);
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_FALSE(r->verified());
  EXPECT_FALSE(r->confident());
  EXPECT_EQ(r->confidence(), 0.0);
  EXPECT_THAT(r->reason(), HasSubstr("not verified"));
  for (const v1::Hypothesis& h : r->hypotheses()) EXPECT_FALSE(h.has_verification());
}

// A region prior keeps the answers near it: around the true pose of a query that is answered
// confidently without one, the same answer; in a frame of no node, none.
TEST_F(RelocalizeEndToEndTest, ARegionPriorKeepsTheAnswersNearIt) {
  const ExcerptMap& excerpt = IntelExcerpt();
  for (size_t k = 0; k < excerpt.queries.size(); ++k) {
    absl::StatusOr<v1::RelocalizeResponse> free = client().Relocalize(Request(excerpt.queries[k]));
    ASSERT_TRUE(free.ok()) << free.status();
    if (!free->confident()) continue;
    const v1::Hypothesis& best = free->hypotheses(0);
    v1::RelocalizeRequest near = Request(excerpt.queries[k]);
    near.mutable_prior()->set_frame(best.frame());
    *near.mutable_prior()->mutable_pose() = best.pose();
    for (double v : {0.25, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0, 0.1}) {
      near.mutable_prior()->mutable_covariance()->add_values(v);
    }
    absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(near);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_GT(r->hypotheses_size(), 0);
    EXPECT_EQ(r->hypotheses(0).frame(), best.frame());
    EXPECT_NEAR(r->hypotheses(0).pose().x_m(), best.pose().x_m(), 0.05);
    EXPECT_NEAR(r->hypotheses(0).pose().y_m(), best.pose().y_m(), 0.05);
    near.mutable_prior()->set_frame(100000);
    r = client().Relocalize(near);
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->hypotheses_size(), 0);
    EXPECT_EQ(r->status(), v1::POSE_STATUS_LOST);
    return;
  }
  FAIL() << "no confident answer to test the prior with";
}

// The call's deadline bounds the search: a deadline too short for it ends the call with
// DEADLINE_EXCEEDED (the worker stops at its next check, core test
// VerifiedRelocalizationTest.ACheckThatFailsStopsTheSearch), and the server answers the next
// call as before.
TEST_F(RelocalizeEndToEndTest, ADeadlineTooShortIsDeadlineExceeded) {
  const ExcerptMap& excerpt = IntelExcerpt();
  client::ClientOptions hurried;
  hurried.deadline = absl::Microseconds(200);
  absl::StatusOr<std::unique_ptr<client::Client>> fast =
      client::Client::Create(absl::StrCat("127.0.0.1:", server_->server->port()), hurried);
  ASSERT_TRUE(fast.ok()) << fast.status();
  for (int i = 0; i < 3; ++i) {
    absl::Status s = (*fast)->Relocalize(Request(excerpt.queries[i])).status();
    EXPECT_EQ(s.code(), absl::StatusCode::kDeadlineExceeded) << s;
  }
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(Request(excerpt.queries[0]));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_GT(r->hypotheses_size(), 0);
}

// Queries against an unchanged stored map reuse what was loaded and indexed; a map deleted and
// stored again under the same name is loaded again.
TEST_F(RelocalizeEndToEndTest, AMapStoredAgainIsLoadedAgain) {
  const ExcerptMap& excerpt = IntelExcerpt();
  for (int i = 0; i < 2; ++i) {
    absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(Request(excerpt.queries[0]));
    ASSERT_TRUE(r.ok()) << r.status();
    EXPECT_EQ(r->map_nodes(), excerpt.map.num_nodes());
  }
  ASSERT_TRUE(client().DeleteMap(kMap).ok());
  core::GraphMap one;
  core::Node first = *excerpt.map.FindNode(excerpt.map.NodeIds().front());
  ASSERT_TRUE(one.AddInitialNode(first).ok());
  ASSERT_TRUE(backend_->ImportMap(kMap, one).ok());
  absl::StatusOr<v1::RelocalizeResponse> r = client().Relocalize(Request(excerpt.queries[0]));
  ASSERT_TRUE(r.ok()) << r.status();
  EXPECT_EQ(r->map_nodes(), 1);
  for (const v1::Hypothesis& h : r->hypotheses()) EXPECT_EQ(h.node(), 0);
}

// A place the map holds twice (the same scan as the first node of two frames, a twin the map
// cannot tell apart): both poses come back, the answer is ambiguous and not confident.
TEST_F(RelocalizeEndToEndTest, ATwinPlaceReturnsBothPosesFlaggedAmbiguous) {
  const ExcerptMap& excerpt = IntelExcerpt();
  const core::Node* source = nullptr;
  for (core::NodeId id : excerpt.map.NodeIds()) {
    const core::Node* node = excerpt.map.FindNode(id);
    if (node->raw_scan.has_value() && node->scan.size() >= 5) {
      source = node;
      break;
    }
  }
  ASSERT_NE(source, nullptr);
  core::GraphMap twins;
  core::Node copy = *source;
  copy.id = core::kNoNode;
  ASSERT_TRUE(twins.AddInitialNode(copy).ok());
  ASSERT_TRUE(twins.AddInitialNode(copy).ok());
  ASSERT_TRUE(backend_->ImportMap("twins", twins).ok());
  absl::StatusOr<v1::RelocalizeResponse> r =
      client().Relocalize(Request(*source->raw_scan, "twins"));
  ASSERT_TRUE(r.ok()) << r.status();
  ASSERT_GE(r->hypotheses_size(), 2) << r->DebugString();
  EXPECT_NE(r->hypotheses(0).frame(), r->hypotheses(1).frame());
  for (int i = 0; i < 2; ++i) {
    EXPECT_NEAR(r->hypotheses(i).pose().x_m(), 0.0, 0.05);
    EXPECT_NEAR(r->hypotheses(i).pose().y_m(), 0.0, 0.05);
  }
  EXPECT_TRUE(r->ambiguous());
  EXPECT_FALSE(r->confident());
  EXPECT_THAT(r->reason(), HasSubstr("ambiguous"));
}

// The backend itself: a check that fails (the deadline passed) stops the search with its status.
TEST_F(RelocalizeEndToEndTest, TheBackendStopsWhenTheCheckFails) {
  RelocalizeQuery query;
  query.map_name = kMap;
  query.scan = IntelExcerpt().queries[0];
  std::atomic<int> calls{0};
  query.check = [&calls]() -> absl::Status {
    if (++calls > 3) return absl::DeadlineExceededError("deadline");
    return absl::OkStatus();
  };
  absl::StatusOr<RelocalizeAnswer> answer = backend_->Relocalize(query);
  EXPECT_EQ(answer.status().code(), absl::StatusCode::kDeadlineExceeded) << answer.status();
  EXPECT_LE(calls.load(), 3 + 1 + 2);  // one more per worker thread at most
}

}  // namespace
}  // namespace panoloc::server
