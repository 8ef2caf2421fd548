//! Drives to expression codes, against the tiny fixture's expression bank.

use std::path::Path;
use travatar::core::package::Package;
use travatar::drive::resolve;
use travatar::{AvatarDrive, AvatarModel, BankEntry};

fn model() -> AvatarModel {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny.travatar");
    AvatarModel::from_package(Package::read(&path).unwrap(), 1).unwrap()
}

#[test]
fn drives_resolve_to_codes_or_say_what_is_wrong() {
    let m = model();
    let z_dim = m.manifest.config.z_dim;
    let bank = &m.manifest.expression_bank;
    assert_eq!(
        resolve(&AvatarDrive::Neutral, &m).unwrap(),
        vec![0.0; z_dim]
    );
    let code: Vec<f32> = (0..z_dim).map(|i| i as f32 * 0.1).collect();
    assert_eq!(
        resolve(&AvatarDrive::ExpressionCode(code.clone()), &m).unwrap(),
        code
    );
    let last = bank.len() - 1;
    assert_eq!(
        resolve(&AvatarDrive::Bank(BankEntry::Index(last)), &m).unwrap(),
        bank[last].z
    );
    assert_eq!(
        resolve(
            &AvatarDrive::Bank(BankEntry::Name(bank[1].name.clone())),
            &m
        )
        .unwrap(),
        bank[1].z
    );
    let e = resolve(&AvatarDrive::ExpressionCode(vec![0.0; 3]), &m).unwrap_err();
    assert!(e.contains('3') && e.contains(&z_dim.to_string()), "{e}");
    let e = resolve(&AvatarDrive::ExpressionCode(vec![f32::NAN; z_dim]), &m).unwrap_err();
    assert!(e.contains("not finite"), "{e}");
    let e = resolve(&AvatarDrive::Bank(BankEntry::Index(bank.len())), &m).unwrap_err();
    assert!(e.contains(&bank.len().to_string()), "{e}");
    let e = resolve(&AvatarDrive::Bank(BankEntry::Name("nope".into())), &m).unwrap_err();
    assert!(e.contains("\"nope\"") && e.contains(&bank[0].name), "{e}");
    let n = m.manifest.expression.as_ref().unwrap().blendshapes.len();
    match &m.expression {
        Some(Ok(_)) => {
            let z0 = resolve(&AvatarDrive::Blendshapes(vec![0.0; n]), &m).unwrap();
            let mut w = vec![0.0; n];
            w[0] = 1.0;
            let z1 = resolve(&AvatarDrive::Blendshapes(w), &m).unwrap();
            assert_eq!(z0.len(), z_dim);
            assert!(z0.iter().chain(&z1).all(|v| v.is_finite()));
            assert_ne!(z0, z1, "the weights change nothing");
            let e = resolve(&AvatarDrive::Blendshapes(vec![0.0; 4]), &m).unwrap_err();
            assert!(e.contains('4') && e.contains(&n.to_string()), "{e}");
        }
        other => {
            if std::env::var("TRAVATAR_REQUIRE_ORT").is_ok_and(|v| v == "1") {
                panic!("ONNX Runtime is required (TRAVATAR_REQUIRE_ORT=1): {other:?}");
            }
            let e = resolve(&AvatarDrive::Blendshapes(vec![0.0; n]), &m).unwrap_err();
            assert!(e.contains("blendshape drive"), "{e}");
        }
    }
}
