//! The `aranet` binary's integration tests, linked as one test binary: each module is one
//! area (the CLI; the service over REST, gRPC and OIP, its metrics and the golden file of the
//! names it shows; training; the shipped model). They run the real binary; the servers listen
//! on 127.0.0.1 only.

// Shared with aranet-geometry's tests, which use `run_python`.
#[path = "../support/python.rs"]
#[allow(dead_code)]
mod python;

mod common;
mod serve_support;

mod backend_choice;
mod cli;
mod examples;
mod model_parity;
mod serve_answers_golden;
mod serve_cli;
mod serve_connections;
mod serve_control;
mod serve_familiarity;
mod serve_golden;
mod serve_grpc;
mod serve_hole_gate;
mod serve_kserve;
mod serve_memory;
mod serve_metrics;
mod serve_oip;
mod serve_plane;
mod serve_priority;
mod serve_rest;
mod serve_tls;
mod serve_tracing;
mod serve_viewer;
mod shipped_model;
mod train_cli;
