//! The variant names on the command line and in run.json.

use clap::ValueEnum;
use travatar_train::train::Variant;

#[test]
fn variant_names_are_the_cli_and_run_json_spelling() {
    let names: Vec<String> = Variant::value_variants().iter().map(|v| v.name()).collect();
    assert_eq!(names, ["ours", "nl", "nl-env", "nl-lcl", "nl-ts"]);
    for v in Variant::value_variants() {
        assert_eq!(Variant::from_str(&v.name(), false), Ok(*v));
    }
    assert!(Variant::from_str("mono", false).is_err());
}
