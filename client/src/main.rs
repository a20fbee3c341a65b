//! Operator tool for tdcimd. (arrives with its issue).

fn main() {
    eprintln!("not built yet");
    std::process::exit(1);
}
