//! `trocar-demo`: the whole system on the built-in simulator (see `trocar_pipeline::demo`).

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "trocar-demo",
    version,
    about = "The trocar demo: sim-robot (a simulated LWR4+ behind FRI on loopback, in a breathing patient, with a nurse push) + the control daemon + the vision service on a synthetic camera, ~30 s, then a report against the goals in a run folder"
)]
struct Args {
    #[command(flatten)]
    demo: trocar_pipeline::demo::DemoArgs,
}

fn main() {
    if let Err(e) = trocar_pipeline::demo::run(Args::parse().demo) {
        eprintln!("error: {}", trocar_shared::error_text::error_chain(e.as_ref()));
        std::process::exit(1);
    }
}
