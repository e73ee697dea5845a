//! The documentation's sample runs are real (issue 5): every `$ triaxfem …` line of
//! `docs/cli.md` is run, in order, in a fresh directory, and must exit 0.

mod common;

use std::process::Command;

#[test]
fn every_sample_run_in_the_cli_docs_succeeds() {
    let doc = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/docs/cli.md")).unwrap();
    let samples: Vec<&str> = doc.lines().filter_map(|l| l.strip_prefix("$ triaxfem ")).collect();
    assert!(samples.len() >= 6, "the sample block is missing: {samples:?}");
    let dir = common::temp_dir("docs-samples");
    for sample in &samples {
        // The samples use no quoting, so whitespace splitting is the shell's parse.
        let args: Vec<&str> = sample.split_whitespace().collect();
        let out = Command::new(env!("CARGO_BIN_EXE_triaxfem")).args(&args).current_dir(&dir).output().unwrap();
        assert!(
            out.status.success(),
            "`triaxfem {sample}` exited with {:?}:\n{}",
            out.status.code(),
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // What the samples say they write is there.
    for file in [
        "results/sample-555/summary.json",
        "results/sample-ptfe/fields.pvd",
        "results/sample-uniaxial/plots/force_strain.png",
        "results/sample-unload/summary.json",
        "results/sample-overlay/force_strain.svg",
        "results/sample-material.csv",
    ] {
        assert!(dir.join(file).exists(), "{file} missing");
    }
}
