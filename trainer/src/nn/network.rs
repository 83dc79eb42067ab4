//! A network as the agent holds it: fully connected layers ([`Mlp`]), with a convolutional
//! [`Encoder`] in front of them when the observations are pixels.
//!
//! Its flat vectors put the encoder's part first: parameters `[encoder | head]`, running
//! statistics `[encoder | head]`. Without an encoder a network is its head, value for value.
//!
//! ```
//! use trainer::nn::encoder::Encoder;
//! use trainer::nn::{Mlp, Network, NetWorkspace, Norm};
//! use rand::SeedableRng;
//! let encoder = Encoder::new([12, 12, 3], &[4, 8], 3, 2, true).unwrap();
//! let head = Mlp::actor(encoder.features(), None, &[16], 1, true);
//! let actor = Network { encoder: Some(encoder), head };
//! let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
//! let params: Vec<f32> = actor.init_params(&mut rng, Some(3e-4));
//! let mut ws = NetWorkspace::new(&actor, 2);
//! let images: Vec<f32> = (0..2 * 12 * 12 * 3).map(|i| (i % 5) as f32 / 5.0).collect();
//! let a = actor.forward(&params, Norm::Batch { running: None }, &images, None, &mut ws);
//! assert!(a.len() == 2 && a.iter().all(|v| v.abs() <= 1.0));
//! ```

use super::encoder::{Encoder, EncoderScratch};
use super::gemm::Real;
use super::mlp::{Gradients, Mlp, Norm, Workspace};
use serde::{Deserialize, Serialize};

/// An encoder (for pixels) and the fully connected layers after it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Network {
    /// The convolutional front, if the network sees images.
    pub encoder: Option<Encoder>,
    /// The fully connected layers: they read the encoder's features, or the observation.
    pub head: Mlp,
}

impl From<Mlp> for Network {
    fn from(head: Mlp) -> Self {
        Network {
            encoder: None,
            head,
        }
    }
}

/// Buffers of a network's passes for a fixed batch.
#[derive(Clone, Debug)]
pub struct NetWorkspace<T> {
    head: Workspace<T>,
    /// The encoder's buffers and the gradient at its features.
    encoder: Option<(EncoderScratch<T>, Vec<T>)>,
}

impl<T: Real> NetWorkspace<T> {
    /// Buffers for `net` at `batch` rows.
    pub fn new(net: &Network, batch: usize) -> Self {
        NetWorkspace {
            head: Workspace::new(&net.head, batch),
            encoder: net.encoder.as_ref().map(|e| {
                (
                    EncoderScratch::new(e, batch),
                    vec![T::zero(); batch * e.features()],
                )
            }),
        }
    }

    /// Splits the head's backward products and the encoder's passes across the current rayon
    /// pool's threads.
    pub fn set_parallel(&mut self, parallel: bool) {
        self.head.set_parallel(parallel);
        if let Some((scratch, _)) = &mut self.encoder {
            scratch.set_parallel(parallel);
        }
    }

    /// The output of the last forward pass.
    pub fn output(&self) -> &[T] {
        self.head.output()
    }
}

/// Splits `norm`'s statistics into the encoder's first `n` and the head's rest.
fn split_norm<'a, T: Copy>(norm: Norm<'a, T>, n: usize) -> (Norm<'a, T>, Norm<'a, T>) {
    match norm {
        Norm::Batch {
            running: Some((stats, momentum)),
        } => {
            let (e, h) = stats.split_at_mut(n);
            (
                Norm::Batch {
                    running: Some((e, momentum)),
                },
                Norm::Batch {
                    running: Some((h, momentum)),
                },
            )
        }
        Norm::Batch { running: None } => {
            (Norm::Batch { running: None }, Norm::Batch { running: None })
        }
        Norm::Running(stats) => {
            let (e, h) = stats.split_at(n);
            (Norm::Running(e), Norm::Running(h))
        }
    }
}

impl Network {
    /// Parameters of the encoder: where the head's start.
    fn encoder_params(&self) -> usize {
        self.encoder.as_ref().map_or(0, Encoder::n_params)
    }

    /// Values in one observation: an image's, or the head's input.
    pub fn input_dim(&self) -> usize {
        match &self.encoder {
            Some(e) => e.layers[0].input_len(),
            None => self.head.input_dim,
        }
    }

    /// Parameters of the whole network.
    pub fn n_params(&self) -> usize {
        self.encoder_params() + self.head.n_params()
    }

    /// Running statistics of every batch norm.
    pub fn n_stats(&self) -> usize {
        self.encoder.as_ref().map_or(0, Encoder::n_stats) + self.head.n_stats()
    }

    /// Width of the output.
    pub fn output_dim(&self) -> usize {
        self.head.output_dim()
    }

    /// Multiply-accumulates of one observation's forward pass.
    pub fn macs(&self) -> usize {
        self.encoder.as_ref().map_or(0, Encoder::macs) + self.head.macs()
    }

    /// Fresh parameters: the encoder's ([`Encoder::init_params`]), then the head's
    /// ([`Mlp::init_params`], its output layer in `+-output_range` if given).
    pub fn init_params<T: Real>(
        &self,
        rng: &mut impl rand::Rng,
        output_range: Option<f64>,
    ) -> Vec<T> {
        let mut params = self
            .encoder
            .as_ref()
            .map_or_else(Vec::new, |e| e.init_params(rng));
        params.extend(self.head.init_params::<T>(rng, output_range));
        params
    }

    /// Running statistics at their start.
    pub fn init_stats<T: Real>(&self) -> Vec<T> {
        let mut stats = self
            .encoder
            .as_ref()
            .map_or_else(Vec::new, Encoder::init_stats);
        stats.extend(self.head.init_stats::<T>());
        stats
    }

    /// Ranges of every weight matrix in the parameter vector, input first, the output
    /// layer's last.
    pub fn weight_ranges(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        let e = self.encoder_params();
        let front = self.encoder.iter().flat_map(Encoder::weight_ranges);
        front.chain(
            self.head
                .weight_ranges()
                .map(move |r| r.start + e..r.end + e),
        )
    }

    /// Runs the network on `x` (batch x [`Network::input_dim`]) and `extra`, as
    /// [`Mlp::forward`]; the output stays in `ws`.
    pub fn forward<'w, T: Real>(
        &self,
        params: &[T],
        norm: Norm<'_, T>,
        x: &[T],
        extra: Option<&[T]>,
        ws: &'w mut NetWorkspace<T>,
    ) -> &'w [T] {
        let NetWorkspace { head, encoder } = ws;
        match (&self.encoder, encoder) {
            (Some(enc), Some((scratch, _))) => {
                let (e, n) = (enc.n_params(), enc.n_stats());
                let (enc_norm, head_norm) = split_norm(norm, n);
                enc.forward(&params[..e], enc_norm, x, scratch);
                self.head
                    .forward(&params[e..], head_norm, scratch.features(), extra, head)
            }
            _ => self.head.forward(params, norm, x, extra, head),
        }
    }

    /// Back-propagates `d_out` through the last forward pass, as [`Mlp::backward`]. With an
    /// encoder, parameter gradients reach through it; the pixels' own gradient is never
    /// needed and cannot be asked for.
    pub fn backward<T: Real>(
        &self,
        params: &[T],
        x: &[T],
        extra: Option<&[T]>,
        ws: &mut NetWorkspace<T>,
        d_out: &[T],
        out: Gradients<'_, T>,
    ) {
        let NetWorkspace { head, encoder } = ws;
        let (Some(enc), Some((scratch, d_features))) = (&self.encoder, encoder) else {
            return self.head.backward(params, x, extra, head, d_out, out);
        };
        assert!(out.input.is_none(), "no gradient is taken at the pixels");
        let e = enc.n_params();
        match out.params {
            Some(grads) => {
                let (d_enc, d_head) = grads.split_at_mut(e);
                let through = Gradients {
                    params: Some(d_head),
                    extra: out.extra,
                    input: Some(&mut d_features[..]),
                };
                let features = scratch.features();
                self.head
                    .backward(&params[e..], features, extra, head, d_out, through);
                enc.backward(&params[..e], x, scratch, d_features, d_enc);
            }
            None => {
                let features = scratch.features();
                self.head
                    .backward(&params[e..], features, extra, head, d_out, out);
            }
        }
    }
}
