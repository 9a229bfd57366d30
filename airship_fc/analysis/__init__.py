"""Judging and showing a flight, whatever produced it: ``metrics`` (metrics.json), ``plots``
(the paper's figures), ``report`` (report.md), ``flightlog`` (any recorded flight -> the
time series the others read; the offline rerun of a tlog). Reads results and logs; never
flies anything."""
