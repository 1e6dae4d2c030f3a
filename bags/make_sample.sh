#!/bin/sh
# Regenerate the sample bag bags/set1 from a data root with the package's own converter.
#
#   bags/make_sample.sh [DATA_ROOT] [SET]      (defaults: ../shared/data/ese650, 1)
#
# Today it is set 1 of the ESE 650 recordings: IMU + Vicon, no camera (~2.6 MB, mcap).
# Pointed at a data root that also has cam/camN.mat (e.g. the simulator's), the same
# command puts the camera frames in as well; keep the result a few MB (--duration).
set -eu
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
data_root=${1:-$repo/../shared/data/ese650}
set_number=${2:-1}
out=$here/set$set_number
cli=${UKF_ORIENTATION:-$repo/.venv/bin/ukf-orientation}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
rm -rf "$out"
"$cli" convert "$data_root" --set "$set_number" -o "$out" --storage mcap ${CONVERT_ARGS:-}
"$cli" bag-info "$out"
