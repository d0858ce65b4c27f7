#!/usr/bin/env python3
"""Writes a CARMEN log whose FLASER lines carry the raw wheel odometry.

In the Radish "corrected" logs the odometry fields of a FLASER line hold the SLAM-corrected
pose, the reference itself, so a batch job with --use-odometry would be given the answer. This
rewrites them with the log's ODOM lines chained as panoloc-eval's --odometry raw does
(tools::ChainRawOdometry): the increment from laser line k to k+1 is (the first ODOM line after
k)^-1 * (the last ODOM line before k+1), the identity when there is none, composed from the
identity at the first laser line. The laser pose fields (the reference) are kept; the ODOM lines
are left out, so that the odometry of a scan is its laser line's.

usage: scripts/carmen_raw_odometry.py IN.log[.gz] OUT.log.gz
"""
import gzip
import math
import sys


def compose(a, b):
    x, y, t = a
    c, s = math.cos(t), math.sin(t)
    return (x + c * b[0] - s * b[1], y + s * b[0] + c * b[1],
            math.atan2(math.sin(t + b[2]), math.cos(t + b[2])))


def inverse(a):
    x, y, t = a
    c, s = math.cos(t), math.sin(t)
    return (-(c * x + s * y), -(-s * x + c * y), -t)


def main(src, dst):
    opener = gzip.open if src.endswith('.gz') else open
    with opener(src, 'rt') as f:
        lines = f.read().splitlines()
    out, chained, first, last, k = [], (0.0, 0.0, 0.0), None, None, 0
    for line in lines:
        fields = line.split()
        if fields and fields[0] == 'ODOM':
            pose = (float(fields[1]), float(fields[2]), float(fields[3]))
            first = pose if first is None else first
            last = pose
            continue
        if fields and fields[0] == 'FLASER':
            n = int(fields[1])
            if k > 0 and first is not None:
                chained = compose(chained, compose(inverse(first), last))
            first = last = None
            fields[2 + n + 3:2 + n + 6] = ['%.6f' % v for v in chained]
            k += 1
            out.append(' '.join(fields))
            continue
        out.append(line)
    with gzip.open(dst, 'wt') as f:
        f.write('\n'.join(out) + '\n')
    print('%d laser lines' % k)


if __name__ == '__main__':
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
