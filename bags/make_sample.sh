#!/bin/sh
# Regenerate the sample bag bags/sample from the package's own embedded default data: a
# short simulated set (IMU + Vicon + a few camera frames), converted with `convert` (the IMU
# calibrated as the player does under the ese650 profile: the board's calibration).
#
#   bags/make_sample.sh              simulated: seed 1, 10 s, camera at 1 fps (~3.5 MB)
#   bags/make_sample.sh DATA_ROOT N  any data root and set instead (e.g. a real recording)
#
# test_bags.py checks that bags/sample is byte for byte what this makes today.
set -eu
here=$(cd "$(dirname "$0")" && pwd)
repo=$(dirname "$here")
cli=${UKF_ORIENTATION:-$repo/.venv/bin/ukf-orientation}
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
out=$here/sample
if [ $# -ge 1 ]; then
    data_root=$1
    set_number=${2:-1}
else
    tmp=$(mktemp -d)
    trap 'rm -rf "$tmp"' EXIT
    data_root=$tmp/data
    set_number=1
    "$cli" simulate "$data_root" --set 1 --seed 1 --duration 10 --fps 1 --texture-size 1024x512 -q
fi
rm -rf "$out"
"$cli" convert "$data_root" --set "$set_number" -o "$out" --storage mcap
"$cli" bag-info "$out"
