// One sample of a servo table's angle stream, as every wire format (CSV,
// NDJSON, the TCP line protocol) parses it and the store keeps it.
#pragma once

namespace servodrift::server {

// One parsed sample: t Unix seconds UTC, the inner (x) and outer (y) axis
// angles in degrees.
struct Sample {
  double t_s = 0;
  double theta_x_deg = 0;
  double theta_y_deg = 0;
};

}  // namespace servodrift::server
