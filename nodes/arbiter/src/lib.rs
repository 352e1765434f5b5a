//! The HEAD transition arbiter as a DDS-free library: the delivery state machine
//! ([`machine::Arbiter`]), the target mux ([`targets::Mux`]) and the goal pixel transfer from the
//! navigation image to the reach color image ([`transfer`], with an ONNX backend in [`onnx`]).
//! The `arbiter` executable wires it to topics; behaviour, topics and parameters: README.md.

pub mod machine;
pub mod onnx;
pub mod params;
pub mod robot;
pub mod targets;
pub mod transfer;

pub use machine::{Arbiter, Effect, EndStatus, Outcome, Phase, TransferJob};
pub use params::{MatcherKind, ParamError, Params, SuccessCheck, TransferParams};
pub use targets::{Forwarded, Mux, MuxParams, Source, Targets};
pub use transfer::{
    make_matcher, transfer, transfer_by_depth, Correspondence, GreyImage, Matcher, RayScene,
    TransferError, Transferred,
};
