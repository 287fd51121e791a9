// A value with its standard error.
#pragma once

namespace servodrift::core {

struct Estimate {
  double value = 0;
  double se = 0;  // standard error, same unit as value; 0 when not available
};

}  // namespace servodrift::core
