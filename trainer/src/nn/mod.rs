//! Neural networks for DDPG: layers with explicit forward and backward passes over a GEMM
//! crate, Adam, and Polyak averaging. Generic over [`Real`] so that gradients can be checked
//! in `f64` against finite differences while training runs in `f32`.

mod adam;
mod batch_norm;
pub mod conv;
mod denormals;
pub mod encoder;
pub mod gemm;
mod layer_norm;
mod mlp;
mod network;

pub use adam::{Adam, soft_update};
pub use denormals::{DenormalGuard, flush_denormals};
pub use gemm::Real;
pub use layer_norm::LN_EPS;
pub use mlp::{
    Activation, BN_EPS, DRQ_TRUNK, FINAL_LAYER_INIT, FINAL_LAYER_INIT_PIXELS, Gradients, LayerSpec,
    Mlp, Norm, Workspace, join,
};
pub use network::{NetWorkspace, Network};
