"""Tools: experiments, plots, benchmarks and probes built on the core and the simulator."""
