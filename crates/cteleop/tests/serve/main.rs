//! `cteleop serve` as its own process on loopback, one module per concern: a killed server
//! resumes bit for bit (`crash`), hostile clients lose or forge nothing (`faults`), the store
//! keeps every bit within bounded resources (`store`), the label page's saves keep exactly what
//! was acknowledged within their memory and disk bounds (`labels`). One test binary, so its
//! tests run side by side.
#![allow(clippy::unwrap_used, clippy::expect_used)] // test helpers

#[path = "../../../teleop-server/tests/support/mod.rs"]
mod support;

mod adapt;
mod connections;
mod crash;
mod faults;
mod lab;
mod labels;
mod store;
