//! CANopen / CiA 402 codec: frames, state machine, scaling. No I/O.
