//! `rigd`: parses the command line and hands over to [`rigd::cli`].

fn main() -> std::process::ExitCode {
    rigd::cli::main()
}
