//! Text that people read: job labels, scenario names, tags and descriptions, authors,
//! token names. One rule for all of them, and the keys that make scenario names unique.
//!
//! A character that is invisible or turns the text around can make a name read as
//! something it is not (a right-to-left override shows `exe.txt` for `txt.exe`), or two
//! names that look alike be different; so no field accepts C0/C1 controls (a description
//! may hold line breaks and tabs), bidirectional controls, or zero-width characters.

use sim_core::Checker;
use unicode_normalization::UnicodeNormalization;
use unicode_security::MixedScript;

/// One line of text at `field`: at most `max_chars`, none of the refused characters.
/// Returns whether it passed.
pub fn check_line(c: &mut Checker, field: &str, text: &str, max_chars: usize) -> bool {
    check(c, field, text, max_chars, false)
}

/// Text of several lines at `field` (a description): as [`check_line`], but line breaks
/// (`\n`, `\r\n`) and tabs are allowed.
pub fn check_paragraphs(c: &mut Checker, field: &str, text: &str, max_chars: usize) -> bool {
    check(c, field, text, max_chars, true)
}

fn check(c: &mut Checker, field: &str, text: &str, max_chars: usize, multiline: bool) -> bool {
    if !c.max_chars(field, text, max_chars) {
        return false;
    }
    let mut chars = text.chars().peekable();
    while let Some(ch) = chars.next() {
        let allowed =
            multiline && (ch == '\n' || ch == '\t' || (ch == '\r' && chars.peek() == Some(&'\n')));
        if let Some(kind) = refused(ch).filter(|_| !allowed) {
            c.push(
                field,
                format!("must not contain {kind} (U+{:04X})", u32::from(ch)),
            );
            return false;
        }
    }
    true
}

/// What kind of refused character `ch` is, if it is one.
fn refused(ch: char) -> Option<&'static str> {
    match ch {
        // C0, DEL and C1.
        _ if ch.is_control() => Some("a control character"),
        // LRE, RLE, PDF, LRO, RLO; LRI, RLI, FSI, PDI; LRM, RLM, ALM.
        '\u{202A}'..='\u{202E}'
        | '\u{2066}'..='\u{2069}'
        | '\u{200E}'
        | '\u{200F}'
        | '\u{061C}' => Some("a bidirectional control character"),
        // ZWSP, ZWNJ, ZWJ, word joiner, BOM (zero-width no-break space).
        '\u{200B}'..='\u{200D}' | '\u{2060}' | '\u{FEFF}' => Some("a zero-width character"),
        _ => None,
    }
}

/// A scenario name (trimmed, passed [`check_line`]) at `field` must not mix scripts
/// within one word: `Lеaky` with a Cyrillic `е` reads as `Leaky` but is another name.
/// Words of one script each (`Boeing 737 Зона`) are fine; so are Japanese's several.
pub fn check_single_script_words(c: &mut Checker, field: &str, name: &str) {
    let mixed = name
        .split(|ch: char| !ch.is_alphanumeric())
        .find(|word| !word.is_single_script());
    if let Some(word) = mixed {
        c.push(
            field,
            format!(
                "the word {word:?} mixes letters of different scripts (e.g. Latin and \
                 Cyrillic), which makes it look like another word"
            ),
        );
    }
}

/// The key two scenario names clash on when equal: NFKC, then Unicode full case folding,
/// then NFKC again (the usual NFKC_Casefold approximation), so that `ÄBC`, `äbc`, `ＡＢＣ`
/// and `abc` with a combining diaeresis are one name.
pub fn name_key(name: &str) -> String {
    let folded = caseless::default_case_fold_str(&name.nfkc().collect::<String>());
    folded.nfkc().collect()
}

/// The confusable skeleton (Unicode TS #39) of a name's [`name_key`]: names that look
/// alike — Cyrillic `а` for Latin `a`, `1` for `l`, `rn` for `m` — share it.
pub fn name_skeleton(name: &str) -> String {
    unicode_security::skeleton(&name_key(name)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn problems(text: &str, multiline: bool) -> Vec<String> {
        let mut c = Checker::new();
        check(&mut c, "f", text, 100, multiline);
        c.into_result(())
            .err()
            .unwrap_or_default()
            .into_iter()
            .map(|e| e.to_string())
            .collect()
    }

    #[test]
    fn controls_bidi_and_zero_width_characters_are_refused_by_name() {
        for (text, kind) in [
            ("a\u{0}b", "a control character (U+0000)"),
            ("a\u{7}b", "a control character (U+0007)"),
            ("a\u{85}b", "a control character (U+0085)"),
            ("a\u{9B}b", "a control character (U+009B)"),
            (
                "txt\u{202E}exe",
                "a bidirectional control character (U+202E)",
            ),
            ("a\u{2066}b", "a bidirectional control character (U+2066)"),
            ("a\u{200F}b", "a bidirectional control character (U+200F)"),
            ("a\u{61C}b", "a bidirectional control character (U+061C)"),
            ("a\u{200B}b", "a zero-width character (U+200B)"),
            ("a\u{200D}b", "a zero-width character (U+200D)"),
            ("a\u{2060}b", "a zero-width character (U+2060)"),
            ("\u{FEFF}ab", "a zero-width character (U+FEFF)"),
        ] {
            for multiline in [false, true] {
                assert_eq!(
                    problems(text, multiline),
                    [format!("f: must not contain {kind}")],
                    "{text:?}"
                );
            }
        }
    }

    #[test]
    fn line_breaks_and_tabs_only_in_paragraphs() {
        let text = "first line\r\n\tsecond\nthird";
        assert!(problems(text, true).is_empty());
        assert_eq!(problems(text, false).len(), 1);
        // A lone carriage return overwrites a terminal's line: no line break.
        assert_eq!(problems("a\rb", true).len(), 1);
        // Letters of any script, dashes and symbols are fine.
        assert!(problems("Zürich – Κέρκυρα – 東京 ✈", false).is_empty());
    }

    #[test]
    fn names_that_differ_by_form_or_case_share_a_key() {
        assert_eq!(name_key("ÄBC"), name_key("äbc"));
        assert_eq!(name_key("A\u{308}bc"), name_key("äbc"));
        assert_eq!(name_key("ＡＢＣ"), name_key("abc"));
        assert_eq!(name_key("Straße"), name_key("STRASSE"));
        assert_eq!(name_key("ΣΑΣ"), name_key("σας"));
        assert_ne!(name_key("abc"), name_key("abd"));
    }

    #[test]
    fn look_alike_names_share_a_skeleton_and_mixed_words_are_refused() {
        // Cyrillic а and е.
        assert_eq!(name_skeleton("L\u{435}\u{430}ky"), name_skeleton("leaky"));
        assert_ne!(name_skeleton("leaky"), name_skeleton("leafy"));
        let mut c = Checker::new();
        check_single_script_words(&mut c, "name", "L\u{435}aky pump");
        assert_eq!(c.error_count(), 1);
        let mut c = Checker::new();
        check_single_script_words(&mut c, "name", "Boeing 737-800 Зона Κέρκυρα 東京テスト");
        assert!(c.is_clean());
    }
}
