//! The committed network is what the pinned netconvert builds from the plain XML sources.

use std::path::Path;
use std::process::Command;

/// The net without netconvert's header comment (it holds the date and the output path).
fn body(xml: &str) -> &str {
    let end = xml.find("-->").map_or(0, |i| i + 3);
    &xml[end..]
}

/// Whether the pinned SUMO is installed; under CI it must be.
fn sumo_installed(root: &Path) -> bool {
    if root.join(".venv/bin/netconvert").exists() {
        return true;
    }
    assert!(
        std::env::var_os("CI").is_none(),
        "SUMO is not installed in .venv: run scripts/setup-sumo.sh (CI must install it)"
    );
    eprintln!("skipped: SUMO not installed here; run scripts/setup-sumo.sh");
    false
}

#[test]
fn sumo_loads_the_network_and_the_base_configuration() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if !sumo_installed(root) {
        return;
    }
    let out = Command::new(root.join(".venv/bin/sumo"))
        .args(["-c", "sumo/t_intersection.sumocfg", "--end", "2"])
        .current_dir(root)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    assert!(
        !text.contains("Error") && !text.contains("Warning"),
        "{text}"
    );
}

#[test]
fn committed_net_matches_a_fresh_netconvert_build() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if !sumo_installed(root) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("fresh.net.xml");
    let status = Command::new(root.join("scripts/build-net.sh"))
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success(), "scripts/build-net.sh failed");
    let fresh = std::fs::read_to_string(&out).unwrap();
    let committed = std::fs::read_to_string(root.join("nets/t_intersection.net.xml")).unwrap();
    assert!(body(&fresh).contains("<junction id=\"C\""));
    assert_eq!(
        body(&fresh),
        body(&committed),
        "rebuild nets/t_intersection.net.xml with scripts/build-net.sh"
    );
}
