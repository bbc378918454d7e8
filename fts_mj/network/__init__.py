"""Who hears whom, and when: the communication graph (A, pins, L, H), the schedules of rest
intervals (given or generated), and the gate every message passes. Pure numbers: this layer
imports nothing of fts_mj but its errors."""
