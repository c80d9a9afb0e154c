//! Helpers for the integration tests: locate the workspace binaries, give
//! every test its own iceoryx2 domain, clean up.
