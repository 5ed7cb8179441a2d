//! The dependency tree is what Cargo.toml says it is: the declared `rust-version` is no older than
//! any resolved dependency needs, and the heavy optional parts of faer (rayon's thread pool,
//! sparse algebra, npy, rand) stay out. Reads `cargo metadata` of the locked tree, offline: nothing
//! is downloaded.

use std::process::Command;

/// `major.minor[.patch]` as three numbers ("1.89" is 1.89.0).
fn version(v: &str) -> [u64; 3] {
    let mut out = [0; 3];
    for (o, p) in out.iter_mut().zip(v.split(['.', '-', '+'])) {
        *o = p.parse().unwrap_or(0);
    }
    out
}

fn metadata() -> serde_json::Value {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let vv = Command::new(&cargo).arg("-vV").output().expect("cargo -vV");
    let vv = String::from_utf8_lossy(&vv.stdout).to_string();
    let host = vv
        .lines()
        .find_map(|l| l.strip_prefix("host: "))
        .expect("cargo -vV names the host")
        .to_string();
    let out = Command::new(&cargo)
        .args([
            "metadata",
            "--format-version",
            "1",
            "--offline",
            "--locked",
            "--filter-platform",
            &host,
            "--manifest-path",
        ])
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml"))
        .output()
        .expect("cargo metadata runs");
    assert!(
        out.status.success(),
        "cargo metadata failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("cargo metadata gives JSON")
}

#[test]
fn declared_rust_version_covers_every_dependency_and_no_heavy_feature_is_on() {
    let m = metadata();
    let packages = m["packages"].as_array().unwrap();
    let ours = packages.iter().find(|p| p["name"] == "reverso").unwrap();
    let declared = version(ours["rust_version"].as_str().unwrap());
    // the declared minimum is exactly the highest one a dependency states (not older, which would
    // promise a build that fails; not newer without a reason written beside it)
    let needed = packages
        .iter()
        .filter(|p| p["name"] != "reverso")
        .filter_map(|p| Some((version(p["rust_version"].as_str()?), p["name"].as_str()?)))
        .max()
        .unwrap();
    assert_eq!(
        declared, needed.0,
        "Cargo.toml's rust-version {declared:?} is not what the dependencies need: {} needs {:?}",
        needed.1, needed.0
    );
    // what the library and binary link: the packages reached from reverso through normal
    // (not dev or build) dependencies
    let resolve = m["resolve"]["nodes"].as_array().unwrap();
    let node = |id: &str| resolve.iter().find(|n| n["id"] == id).unwrap();
    let root = m["resolve"]["root"].as_str().unwrap().to_string();
    let mut linked = vec![root.clone()];
    let mut i = 0;
    while i < linked.len() {
        let n = node(&linked[i]);
        for d in n["deps"].as_array().unwrap() {
            let normal = d["dep_kinds"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k["kind"].is_null());
            let id = d["pkg"].as_str().unwrap().to_string();
            if normal && !linked.contains(&id) {
                linked.push(id);
            }
        }
        i += 1;
    }
    let name_of = |id: &str| -> String {
        packages
            .iter()
            .find(|p| p["id"] == id)
            .and_then(|p| p["name"].as_str())
            .unwrap_or("")
            .to_string()
    };
    let names: Vec<String> = linked.iter().map(|id| name_of(id)).collect();
    for heavy in ["rayon", "npyz", "pest", "rand", "rand_distr"] {
        assert!(
            !names.iter().any(|n| n == heavy),
            "`{heavy}` is linked again; faer and nalgebra are meant to be built without default \
             features, and rand_chacha's rand_core gives the generator's traits"
        );
    }
    // faer's resolved features: dense linear algebra only
    let faer = linked
        .iter()
        .find(|id| name_of(id) == "faer")
        .map(|id| node(id))
        .expect("faer is linked");
    let features: Vec<&str> = faer["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| f.as_str())
        .collect();
    assert!(!features.contains(&"rayon"), "{features:?}");
    assert!(!features.contains(&"sparse"), "{features:?}");
}
