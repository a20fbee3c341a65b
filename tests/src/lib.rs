//! Support harness for the process-level integration tests.
