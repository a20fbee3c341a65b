//! Reference measurements used by `bench/run`; the code is in the binaries.
