//! With `--features distributed` (needs OpenMPI): 2 ranks of the `ddppo_toy` example hold
//! bit-identical parameters after 3 updates.

#[test]
fn two_mpi_ranks_stay_bit_identical() {
    // the example is built next to this test binary: target/<profile>/examples/ddppo_toy
    let exe = std::env::current_exe().unwrap();
    let example = exe
        .parent()
        .unwrap()
        .parent()
        .unwrap()
        .join("examples")
        .join("ddppo_toy");
    assert!(
        example.exists(),
        "{} not built (cargo test builds examples)",
        example.display()
    );
    let out = std::process::Command::new("mpirun")
        .args(["--allow-run-as-root", "--oversubscribe", "-np", "2"])
        .arg(&example)
        .arg("3")
        .output()
        .expect("mpirun (apt-get install -y openmpi-bin) must be on PATH");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "mpirun failed\n{stdout}\n{stderr}");
    assert!(
        stdout.contains("2 ranks") && stdout.contains("bit-identical"),
        "{stdout}\n{stderr}"
    );
}
