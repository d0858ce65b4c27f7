#ifndef PANOLOC_STORAGE_SCAN_CODEC_H_
#define PANOLOC_STORAGE_SCAN_CODEC_H_

#include <cstdint>
#include <span>
#include <vector>

#include "absl/status/statusor.h"
#include "core/line_segment.h"
#include "core/scan.h"

namespace panoloc::storage {

// Compact, versioned binary blobs for scans. Every number is little-endian; doubles are IEEE 754
// binary64, so a round trip is bit-exact.
//
// Header (16 bytes):
//   offset 0  char[4]  magic: "PLSS" for a core::SegmentScan, "PLRS" for a raw core::Scan
//   offset 4  u16      format version (kScanBlobVersion)
//   offset 6  u16      flags, 0 (reserved)
//   offset 8  u32      payload length in bytes (the blob is exactly 16 + this long)
//   offset 12 u32      CRC-32 (IEEE 802.3, reflected, poly 0xEDB88320, as zlib) of the payload
//
// SegmentScan payload, version 1:
//   f64 stamp_s; u8 cyclic;
//   sensor: f64 field_of_view_rad, angular_resolution_rad, min_range_m, max_range_m;
//   u32 num_segments, then per segment (172 bytes):
//     f64 a_m, alpha_rad, rho_s_rad, rho_e_rad; i32 num_points;
//     f64 mean.x, mean.y, covariance(0,0), (0,1), (1,0), (1,1), lambda1, lambda2,
//         v1.x, v1.y, v2.x, v2.y, start_point.x, start_point.y, end_point.x, end_point.y;
//     i32 first_index, last_index;
//   u32 num_corners, then per corner (56 bytes):
//     i32 first_segment, second_segment;
//     f64 alpha_first_rad, alpha_second_rad, r_m, rho_rad, point.x, point.y.
//
// Raw Scan payload, version 1:
//   f64 stamp_s; sensor as above; u32 num_samples; u8 has_amplitudes;
//   f64 ranges_m[num_samples]; f64 angles_rad[num_samples]; u8 amplitudes[num_samples] if any.
//
// Decoding is total: a short, oversized or corrupt blob, a wrong magic, a checksum mismatch,
// counts that do not fit, values that violate the types' invariants (non-finite numbers,
// num_points < 2, corner indices out of range) or trailing bytes give DataLoss with the reason;
// a version newer than this build gives FailedPrecondition.

inline constexpr uint16_t kScanBlobVersion = 1;
inline constexpr size_t kScanBlobHeaderSize = 16;

std::vector<uint8_t> EncodeSegmentScan(const core::SegmentScan& scan);
absl::StatusOr<core::SegmentScan> DecodeSegmentScan(std::span<const uint8_t> blob);

std::vector<uint8_t> EncodeRawScan(const core::Scan& scan);
absl::StatusOr<core::Scan> DecodeRawScan(std::span<const uint8_t> blob);

// CRC-32 as used in the header, exposed for tests.
uint32_t Crc32(std::span<const uint8_t> data);

}  // namespace panoloc::storage

#endif  // PANOLOC_STORAGE_SCAN_CODEC_H_
