# metrics: the process's counters, gauges and histograms (Prometheus text).
# Standard library only, so every room may count.
servodrift_room(metrics metrics.cc)
