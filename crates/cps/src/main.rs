//! The `cps` program (under construction: the experiments are not wired in yet).

fn main() {
    println!("cps: the experiment runner is not implemented yet; see README.md");
}
