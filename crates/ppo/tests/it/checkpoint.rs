use candle_core::{DType, Device, Tensor, Var};
use ppo::{Adam, AdamConfig, PpoConfig, PpoError as Error};
use serde::{Deserialize, Serialize};

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct Meta {
    update: u64,
    note: String,
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ppo-ckpt-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn round_trip_keeps_tensors_optimizer_and_metadata() {
    let dev = Device::Cpu;
    let dir = tmp("rt");
    let path = dir.join("a.safetensors");
    let w = Var::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0], (2, 3), &dev).unwrap();
    let b = Var::from_slice(&[0.5f32], 1, &dev).unwrap();
    let vars = vec![
        ("net.w".to_string(), w.clone()),
        ("net.b".to_string(), b.clone()),
    ];
    let mut opt = Adam::new(vars.clone(), AdamConfig::from(&PpoConfig::default())).unwrap();
    opt.step(&[
        Tensor::ones(1, DType::F32, &dev).unwrap(),
        Tensor::ones((2, 3), DType::F32, &dev).unwrap(),
    ])
    .unwrap();
    let mut tensors = ppo::var_tensors(&vars);
    tensors.push((
        "counts".into(),
        Tensor::from_slice(&[7u32, 9], 2, &dev).unwrap(),
    ));
    let meta = Meta {
        update: 12,
        note: "x".into(),
    };
    ppo::save_checkpoint(&path, &tensors, Some(&opt), &meta).unwrap();
    // nothing but the checkpoint is left in the folder
    let names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names, vec![std::ffi::OsString::from("a.safetensors")]);

    let ck = ppo::load_checkpoint::<Meta>(&path, &dev).unwrap();
    assert_eq!(ck.meta, meta);
    assert_eq!(
        ck.tensors.keys().collect::<Vec<_>>(),
        vec!["counts", "net.b", "net.w"]
    );
    assert_eq!(ck.tensors["counts"].to_vec1::<u32>().unwrap(), vec![7, 9]);
    // weights into fresh variables, moments into a fresh optimizer
    let w2 = Var::zeros((2, 3), DType::F32, &dev).unwrap();
    let b2 = Var::zeros(1, DType::F32, &dev).unwrap();
    let vars2 = vec![("net.w".to_string(), w2.clone()), ("net.b".to_string(), b2)];
    ppo::assign_vars(&vars2, &ck.tensors).unwrap();
    assert_eq!(
        ppo::flat_params(&vars2).unwrap(),
        ppo::flat_params(&vars).unwrap()
    );
    let mut opt2 = Adam::new(vars2.clone(), AdamConfig::from(&PpoConfig::default())).unwrap();
    opt2.load_state(ck.optimizer.as_ref().unwrap()).unwrap();
    assert_eq!(opt2.step_count(), 1);
    let g = [
        Tensor::full(0.3f32, 1, &dev).unwrap(),
        Tensor::full(-0.2f32, (2, 3), &dev).unwrap(),
    ];
    opt.step(&g).unwrap();
    opt2.step(&g).unwrap();
    assert_eq!(
        ppo::flat_params(&vars2).unwrap(),
        ppo::flat_params(&vars).unwrap()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_files_and_mismatches_are_clear_errors() {
    let dev = Device::Cpu;
    let dir = tmp("bad");
    let missing = dir.join("missing.safetensors");
    let e = ppo::load_checkpoint::<Meta>(&missing, &dev).unwrap_err();
    assert!(
        matches!(e, Error::Io { .. }) && e.to_string().contains("missing.safetensors"),
        "{e}"
    );
    let junk = dir.join("junk.safetensors");
    std::fs::write(&junk, b"not a checkpoint").unwrap();
    let e = ppo::load_checkpoint::<Meta>(&junk, &dev).unwrap_err();
    assert!(
        e.to_string().contains("junk.safetensors") && e.to_string().contains("safetensors"),
        "{e}"
    );

    let w = Var::zeros(3, DType::F32, &dev).unwrap();
    let vars = vec![("w".to_string(), w)];
    let reserved = vec![(
        "optimizer.x".to_string(),
        Tensor::zeros(1, DType::F32, &dev).unwrap(),
    )];
    assert!(ppo::save_checkpoint(&dir.join("r.safetensors"), &reserved, None, &()).is_err());
    let path = dir.join("ok.safetensors");
    ppo::save_checkpoint(
        &path,
        &ppo::var_tensors(&vars),
        None,
        &Meta {
            update: 1,
            note: String::new(),
        },
    )
    .unwrap();
    let ck = ppo::load_checkpoint::<Meta>(&path, &dev).unwrap();
    assert!(ck.optimizer.is_none());
    let other = vec![("w".to_string(), Var::zeros(4, DType::F32, &dev).unwrap())];
    let e = ppo::assign_vars(&other, &ck.tensors).unwrap_err();
    assert!(e.to_string().contains("\"w\""), "{e}");
    let e = ppo::load_checkpoint::<Vec<u8>>(&path, &dev).unwrap_err();
    assert!(e.to_string().contains("metadata"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
