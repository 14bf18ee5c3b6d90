#!/usr/bin/env bash
# more_data.sh: lays out the other public KITTI frames found for issue 40, next to the shared
# ones, in the layouts cbw reads. Nothing is downloaded: pass checkouts of the two public
# repositories the shared frames came from (../shared/data/README.md).
#   UDACITY: a checkout of udacity/SFND_3D_Object_Tracking (images/KITTI/2011_09_26: 78 frames
#            and velodyne scans of the shared raw drive; the shared folder holds frames 0-49)
#   CV:      a checkout of niconielsen32/ComputerVision (VisualOdometry/KITTI_sequence_2: 51
#            grey odometry frames with poses, a right turn of about 95 degrees)
#   DATA:    the shared data folder (for the raw drive's calibration)
#   OUT:     where to write (scratch; the frames are CC BY-NC-SA: keep them out of the repository)
# Writes OUT/kitti-raw-2011_09_26-78 (KITTI raw layout, frames 0-77) and
# OUT/kitti-odometry-gray-turn (KITTI odometry layout, sequence "00", a placeholder name: its
# focal length, 718.856 px, is that of sequences 00-02 and 13-21).
set -euo pipefail
: "${UDACITY:?set UDACITY to a checkout of udacity/SFND_3D_Object_Tracking}"
: "${CV:?set CV to a checkout of niconielsen32/ComputerVision}"
: "${DATA:?set DATA to the shared data folder}"
: "${OUT:?set OUT to a scratch folder}"

src=$UDACITY/images/KITTI/2011_09_26
[ -d "$src/image_02/data" ] || { echo "more_data.sh: $src/image_02/data not found" >&2; exit 1; }
raw=$OUT/kitti-raw-2011_09_26-78
drive=$raw/2011_09_26/2011_09_26_drive_0000_sync
mkdir -p "$drive/image_02/data" "$drive/velodyne_points/data"
cp "$DATA"/kitti-raw-2011_09_26/2011_09_26/calib_*.txt "$raw/2011_09_26/"
cp "$src"/image_02/data/*.png "$drive/image_02/data/"
cp "$src"/velodyne_points/data/*.bin "$drive/velodyne_points/data/"
# The shared frames must be the same files (checked, so that scores stay comparable).
for f in "$DATA"/kitti-raw-2011_09_26/2011_09_26/2011_09_26_drive_0000_sync/image_02/data/*.png; do
  cmp -s "$f" "$drive/image_02/data/$(basename "$f")" || { echo "more_data.sh: $f differs from the checkout's" >&2; exit 1; }
done
echo "$raw: $(ls "$drive/image_02/data" | wc -l) frames"

seq=$CV/VisualOdometry/KITTI_sequence_2
[ -f "$seq/poses.txt" ] || { echo "more_data.sh: $seq/poses.txt not found" >&2; exit 1; }
odom=$OUT/kitti-odometry-gray-turn
mkdir -p "$odom/sequences/00/image_0" "$odom/poses"
cp "$seq"/image_l/*.png "$odom/sequences/00/image_0/"
# The repository's calib.txt holds the P0 and P1 rows without their names.
awk 'NR <= 2 { printf "P%d: %s\n", NR - 1, $0 }' "$seq/calib.txt" > "$odom/sequences/00/calib.txt"
cp "$seq/poses.txt" "$odom/poses/00.txt"
echo "$odom: $(ls "$odom/sequences/00/image_0" | wc -l) frames, $(wc -l < "$odom/poses/00.txt") poses"
