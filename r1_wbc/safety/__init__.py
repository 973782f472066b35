"""The safety supervisor (per-group directives from watchdogs, faults and the e-stop) and the output guard."""
