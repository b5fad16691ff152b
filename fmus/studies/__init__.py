"""Studies: reference loops, metrics, scene generators, sweeps, reports and benches; may import every layer."""
