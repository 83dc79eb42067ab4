//! Runs the pendulum-sized zoo update in a loop, for profilers: `cargo run --release -p trainer --example update_loop`.
use trainer::{agent::Agent, config::Config, replay::Batch};
fn main() {
    let cfg = Config::preset(trainer::config::Preset::Zoo);
    let mut agent = Agent::new(&cfg, 3, 1);
    let mut b = Batch::new(cfg.batch_size, 3, 1);
    for (i, v) in b.obs.iter_mut().chain(&mut b.next_obs).enumerate() {
        *v = ((i * 7919) % 200) as f32 / 100.0 - 1.0;
    }
    let t = std::time::Instant::now();
    let n = 500;
    for _ in 0..n {
        agent.update(&b);
    }
    println!(
        "{:.3} ms per update",
        t.elapsed().as_secs_f64() * 1e3 / n as f64
    );
}
