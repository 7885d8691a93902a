//! Whatever the text, the loader returns a value or an error; it never panics, and an error's
//! place lies inside the text.

use proptest::prelude::*;

const BASE: &str = include_str!("../../../config/dockd.toml");

fn check(text: &str) -> Result<(), TestCaseError> {
    if let Err(e) = dock_config::parse(text, "fuzz.toml") {
        if let Some(l) = e.location {
            let lines = text.split('\n').count();
            prop_assert!(
                l.line >= 1 && l.line <= lines,
                "line {} of {lines}: {e}",
                l.line
            );
            prop_assert!(l.column >= 1, "{e}");
        }
        prop_assert!(!e.to_string().is_empty());
    }
    let _ = dock_config::parse_stations(text, "fuzz.toml");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,400}") {
        check(&text)?;
    }

    #[test]
    fn edited_example_never_panics(
        at in 0usize..BASE.len(),
        cut in 0usize..40,
        insert in prop::sample::select(vec![
            "", "0", "-1", "nan", "inf", "1e308", "\"\"", "[", "]", "{", "}", "=", "\n",
            "[[station]]\n", "[[station.marker]]\n", "[[scanner]]\n", "code = 0", "x = 1",
            "faces = []", "bits = 32", "\"127.0.0.1:0\"", "yaw_deg = 1e300", "#",
        ]),
    ) {
        let mut at = at;
        while !BASE.is_char_boundary(at) {
            at -= 1;
        }
        let mut end = (at + cut).min(BASE.len());
        while !BASE.is_char_boundary(end) {
            end -= 1;
        }
        let text = format!("{}{}{}", &BASE[..at], insert, &BASE[end..]);
        check(&text)?;
    }
}
