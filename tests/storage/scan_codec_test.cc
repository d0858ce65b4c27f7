#include "storage/scan_codec.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstring>
#include <string>

#include "tests/storage/test_util.h"

namespace panoloc::storage {
namespace {

using ::panoloc::storage::testing::MakeRawScan;
using ::panoloc::storage::testing::MakeSegmentScan;
using ::testing::HasSubstr;

void ExpectBitEqual(const core::LineSegment& a, const core::LineSegment& b) {
  EXPECT_EQ(a.a_m, b.a_m);
  EXPECT_EQ(a.alpha_rad, b.alpha_rad);
  EXPECT_EQ(a.rho_s_rad, b.rho_s_rad);
  EXPECT_EQ(a.rho_e_rad, b.rho_e_rad);
  EXPECT_EQ(a.num_points, b.num_points);
  EXPECT_EQ(a.mean, b.mean);
  EXPECT_EQ(a.covariance, b.covariance);
  EXPECT_EQ(a.lambda1, b.lambda1);
  EXPECT_EQ(a.lambda2, b.lambda2);
  EXPECT_EQ(a.v1, b.v1);
  EXPECT_EQ(a.v2, b.v2);
  EXPECT_EQ(a.start_point, b.start_point);
  EXPECT_EQ(a.end_point, b.end_point);
  EXPECT_EQ(a.first_index, b.first_index);
  EXPECT_EQ(a.last_index, b.last_index);
}

TEST(ScanCodecTest, Crc32MatchesTheStandardCheckValue) {
  const std::string check = "123456789";
  EXPECT_EQ(Crc32({reinterpret_cast<const uint8_t*>(check.data()), check.size()}), 0xCBF43926u);
}

TEST(ScanCodecTest, SegmentScanRoundTripIsBitExact) {
  const core::SegmentScan scan = MakeSegmentScan(3);
  const std::vector<uint8_t> blob = EncodeSegmentScan(scan);
  ASSERT_EQ(blob.size(), kScanBlobHeaderSize + 8 + 1 + 32 + 4 + 3 * 172 + 4 + 56);
  EXPECT_EQ(std::string(blob.begin(), blob.begin() + 4), "PLSS");
  EXPECT_EQ(blob[4] | blob[5] << 8, kScanBlobVersion);
  absl::StatusOr<core::SegmentScan> decoded = DecodeSegmentScan(blob);
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->stamp_s, scan.stamp_s);
  EXPECT_EQ(decoded->cyclic, scan.cyclic);
  EXPECT_EQ(decoded->sensor.angular_resolution_rad, scan.sensor.angular_resolution_rad);
  EXPECT_EQ(decoded->sensor.field_of_view_rad, scan.sensor.field_of_view_rad);
  ASSERT_EQ(decoded->size(), scan.size());
  for (int i = 0; i < scan.size(); ++i) ExpectBitEqual(decoded->segments[i], scan.segments[i]);
  ASSERT_EQ(decoded->corners.size(), 1u);
  EXPECT_EQ(decoded->corners[0].point, scan.corners[0].point);
  EXPECT_EQ(decoded->corners[0].rho_rad, scan.corners[0].rho_rad);
  EXPECT_EQ(decoded->corners[0].second_segment, 1);
}

TEST(ScanCodecTest, EmptySegmentScanRoundTrips) {
  absl::StatusOr<core::SegmentScan> decoded = DecodeSegmentScan(EncodeSegmentScan({}));
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->size(), 0);
}

TEST(ScanCodecTest, RawScanRoundTripIsBitExact) {
  const core::Scan scan = MakeRawScan(5);
  absl::StatusOr<core::Scan> decoded = DecodeRawScan(EncodeRawScan(scan));
  ASSERT_TRUE(decoded.ok()) << decoded.status();
  EXPECT_EQ(decoded->ranges_m(), scan.ranges_m());
  EXPECT_EQ(decoded->angles_rad(), scan.angles_rad());
  EXPECT_EQ(decoded->amplitudes(), scan.amplitudes());
  EXPECT_EQ(decoded->num_valid(), scan.num_valid());
  EXPECT_EQ(decoded->stamp_s(), scan.stamp_s());
}

TEST(ScanCodecTest, EveryFlippedByteIsDetected) {
  const std::vector<uint8_t> blob = EncodeSegmentScan(MakeSegmentScan(1));
  for (size_t i = 0; i < blob.size(); ++i) {
    std::vector<uint8_t> corrupt = blob;
    corrupt[i] ^= 0x5A;
    const absl::Status status = DecodeSegmentScan(corrupt).status();
    EXPECT_FALSE(status.ok()) << "byte " << i;
  }
}

TEST(ScanCodecTest, EveryTruncationIsDataLoss) {
  const std::vector<uint8_t> blob = EncodeSegmentScan(MakeSegmentScan(1));
  for (size_t n = 0; n < blob.size(); ++n) {
    const absl::Status status =
        DecodeSegmentScan(std::span<const uint8_t>(blob.data(), n)).status();
    EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss) << n << " bytes: " << status;
  }
  const std::vector<uint8_t> raw = EncodeRawScan(MakeRawScan(1));
  for (size_t n : {size_t{0}, size_t{10}, size_t{16}, raw.size() / 2, raw.size() - 1}) {
    EXPECT_EQ(DecodeRawScan(std::span<const uint8_t>(raw.data(), n)).status().code(),
              absl::StatusCode::kDataLoss);
  }
}

TEST(ScanCodecTest, ReportsTheReason) {
  std::vector<uint8_t> blob = EncodeSegmentScan(MakeSegmentScan(1));
  std::vector<uint8_t> flipped = blob;
  flipped.back() ^= 1;
  EXPECT_THAT(DecodeSegmentScan(flipped).status().message(), HasSubstr("checksum mismatch"));
  blob.pop_back();
  EXPECT_THAT(DecodeSegmentScan(blob).status().message(), HasSubstr("truncated"));
  EXPECT_THAT(DecodeRawScan(EncodeSegmentScan(MakeSegmentScan(1))).status().message(),
              HasSubstr("bad magic"));
}

TEST(ScanCodecTest, NewerVersionIsFailedPrecondition) {
  std::vector<uint8_t> blob = EncodeSegmentScan(MakeSegmentScan(1));
  blob[4] = kScanBlobVersion + 1;
  EXPECT_EQ(DecodeSegmentScan(blob).status().code(), absl::StatusCode::kFailedPrecondition);
}

// A blob with a valid checksum but absurd content (e.g. written by a buggy build) is still
// refused instead of crashing.
TEST(ScanCodecTest, ValidChecksumOverAbsurdCountIsDataLoss) {
  std::vector<uint8_t> blob = EncodeSegmentScan(MakeSegmentScan(1));
  // Segment count at payload offset 8 + 1 + 32.
  const size_t at = kScanBlobHeaderSize + 41;
  blob[at] = blob[at + 1] = blob[at + 2] = blob[at + 3] = 0xFF;
  const uint32_t crc = Crc32(std::span<const uint8_t>(blob).subspan(kScanBlobHeaderSize));
  for (int i = 0; i < 4; ++i) blob[12 + i] = static_cast<uint8_t>(crc >> (8 * i));
  const absl::Status status = DecodeSegmentScan(blob).status();
  EXPECT_EQ(status.code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(status.message(), HasSubstr("segment count"));
}

// Issue 18, item 7a: a stored blob whose sensor would make the engine's per-segment work
// unbounded, or whose values overflow its arithmetic, is DataLoss and never loaded.
TEST(ScanCodecTest, UnboundedSensorsAndValuesAreDataLoss) {
  core::SegmentScan tiny = MakeSegmentScan(1);
  tiny.sensor.angular_resolution_rad = 3e-9;
  absl::StatusOr<core::SegmentScan> decoded = DecodeSegmentScan(EncodeSegmentScan(tiny));
  EXPECT_EQ(decoded.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(decoded.status().message(), HasSubstr("angular_resolution_rad"));
  core::SegmentScan huge = MakeSegmentScan(1);
  huge.segments[0].a_m = 1e300;
  decoded = DecodeSegmentScan(EncodeSegmentScan(huge));
  EXPECT_EQ(decoded.status().code(), absl::StatusCode::kDataLoss);
  EXPECT_THAT(decoded.status().message(), HasSubstr("segments[0]"));
}

}  // namespace
}  // namespace panoloc::storage
