# Lightning's CSV logger (metrics.csv) plus image panels as PNGs next to it.
kind: csv
