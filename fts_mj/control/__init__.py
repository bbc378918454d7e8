"""The followers' control law: its parameters, sig, the per-agent reference (message
passing through the gate) and the compiled fast path. The law's arithmetic is written in
these two places only."""
