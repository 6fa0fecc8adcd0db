"""The offline tools: the simulator, run reports (trace, log, summary), figures and the plain
reference implementation of the index."""
