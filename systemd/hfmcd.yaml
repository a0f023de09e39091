# /etc/hfmcd/hfmcd.yaml: this chair's parameters. Install with
#   install -m 644 systemd/hfmcd.yaml /etc/hfmcd/hfmcd.yaml
# Every key is optional: what is left out keeps its default (README, "Parameters";
# `hfmcd param list` on a running daemon). Unknown keys, wrong types and out-of-range
# values stop the daemon at start with exit status 78, naming key, value and range,
# and systemd does not restart it (RestartPreventExitStatus=78).
#
# Measure these on the chair before the first ride:
chair:
  wheel_radius_m: 0.30          # drive wheel radius, m
  track_m: 0.56                 # distance between the drive wheels' contact points, m
bus:
  bitrate: 1000000              # must match can0 (80-hfmcd-can0.network, hfmcd-can@.service)
loop:
  rate_hz: 500                  # refused above what the bitrate carries (hfmcd dbc load)
# Sensor calibration and the rider's model come from commissioning (README,
# "Commissioning"): `hfmcd calibrate`, `hfmcd identify`, then `hfmcd param save`, which
# writes /var/lib/hfmcd/params.yaml over these values. Until a calibration exists the
# daemon does not arm the assist.
