//! The `triaxfem` command line: a thin layer over the library (see `cli`).

use std::process::ExitCode;

use clap::Parser;

#[macro_use]
mod cli;

use cli::args::{Cli, Command};
use cli::commands;
use cli::error::{CliError, Failure};

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                let _ = e.print();
                return ExitCode::SUCCESS;
            }
            // One line: clap's first line already reads "error: …"; the choices of
            // an enumerated option, on a line of their own, are appended to it.
            let text = e.render().to_string();
            let first = text.lines().next().unwrap_or("error: invalid arguments");
            match text.lines().map(str::trim).find(|l| l.starts_with("[possible values:")) {
                Some(choices) => note!("{first} {choices}"),
                None => note!("{first}"),
            }
            return ExitCode::from(Failure::Input.exit_code());
        }
    };
    let result = match cli.command {
        Some(Command::Mesh { mesh }) => commands::mesh::mesh_info(&mesh),
        Some(Command::BenchLinear { all_methods }) => commands::bench::bench_linear(all_methods),
        Some(Command::Plot { dirs, out }) => commands::plot::plot(&dirs, out),
        Some(Command::Bench(args)) => commands::bench::bench(&args),
        Some(Command::Sweep(args)) => commands::sweep::sweep(&args),
        Some(Command::Calibrate { dirs, out, pressure, min_strain, fix_bulk_modulus, fix_beta }) => {
            commands::calibrate::calibrate(&dirs, &out, pressure, min_strain, fix_bulk_modulus, fix_beta)
        }
        Some(Command::Fit(args)) => commands::fit::fit(&args),
        Some(Command::Material { path, strain, steps, material, out }) => {
            commands::material::material_path(path, strain, steps, &material, out.as_deref())
        }
        None if cli.run.resume.is_some() => commands::run::resume(&cli.run),
        None => match commands::run::build_configs(&cli.run) {
            Err(e) => Err(CliError::input(e)),
            Ok(configs) => commands::run::run_cases(configs),
        },
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            e.print();
            ExitCode::from(e.failure.exit_code())
        }
    }
}
