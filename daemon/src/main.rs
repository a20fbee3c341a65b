//! The real-time TDCIM daemon. (arrives with its issue).

fn main() {
    eprintln!("not built yet");
    std::process::exit(1);
}
