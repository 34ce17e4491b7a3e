//! The `cumulus` executable; the command line itself is [`cumulus::cli`].

fn main() -> std::process::ExitCode {
    cumulus::cli::main()
}
