"""Safety-interlock verification (issue 9): requirement scenarios over the bus, with fault injection."""
