//! Secrets: random session, link and token secrets, stored only as SHA-256 hashes; API
//! tokens with a checksum suffix so that a leaked one can be recognised by a scanner; and
//! Argon2id password hashes as PHC strings.

use std::sync::LazyLock;

use argon2::Argon2;
use argon2::password_hash::{PasswordHash, PasswordHasher, PasswordVerifier, SaltString};
use base64::Engine;
use base64::engine::general_purpose::URL_SAFE_NO_PAD;
use rand::RngCore;
use sha2::{Digest, Sha256};

/// Every API token starts so, which is what a secret scanner looks for.
pub const TOKEN_PREFIX: &str = "csdlab_";
/// 256 random bits, base64url: 43 characters.
const SECRET_CHARS: usize = 43;
/// The CRC-32 of the random part, 8 hex digits.
const CHECKSUM_CHARS: usize = 8;

/// Random bytes from rand's thread-local CSPRNG (ChaCha, seeded by the operating system).
fn random_bytes<const N: usize>() -> [u8; N] {
    let mut bytes = [0u8; N];
    rand::rng().fill_bytes(&mut bytes);
    bytes
}

/// 256 random bits, base64url.
pub fn random_secret() -> String {
    URL_SAFE_NO_PAD.encode(random_bytes::<32>())
}

/// A new API token: `csdlab_`, 256 random bits, and their CRC-32.
pub fn new_token() -> String {
    let secret = random_secret();
    let checksum = crc32fast::hash(secret.as_bytes());
    format!("{TOKEN_PREFIX}{secret}{checksum:08x}")
}

/// Whether `text` has a token's shape and checksum: a mistyped or truncated token is
/// told apart from a revoked one without a database look-up.
pub fn is_token(text: &str) -> bool {
    let Some(rest) = text.strip_prefix(TOKEN_PREFIX) else {
        return false;
    };
    if rest.len() != SECRET_CHARS + CHECKSUM_CHARS || !rest.is_ascii() {
        return false;
    }
    let (secret, checksum) = rest.split_at(SECRET_CHARS);
    u32::from_str_radix(checksum, 16).is_ok_and(|sum| {
        checksum
            .bytes()
            .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
            && sum == crc32fast::hash(secret.as_bytes())
    })
}

/// How a secret is stored: its SHA-256, hex. The secrets are 256 random bits, so a fast
/// hash is enough; passwords, which are not, take Argon2id.
pub fn sha256_hex(secret: &str) -> String {
    Sha256::digest(secret.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// An Argon2id PHC string of `password` with a fresh salt.
pub fn hash_password(password: &str) -> String {
    let salt = SaltString::encode_b64(&random_bytes::<16>()).expect("16 bytes make a salt");
    Argon2::default()
        .hash_password(password.as_bytes(), &salt)
        .expect("Argon2id hashes any password")
        .to_string()
}

/// Whether `password` matches the PHC string `hash`. With no hash (an unknown user, or
/// one without a password) a dummy hash is checked anyway, so that the answer takes as
/// long and tells nothing about which users exist.
pub fn verify_password(hash: Option<&str>, password: &str) -> bool {
    static DUMMY: LazyLock<String> = LazyLock::new(|| hash_password("not the password"));
    let (hash, real) = match hash {
        Some(hash) => (hash, true),
        None => (DUMMY.as_str(), false),
    };
    let matches = PasswordHash::new(hash).is_ok_and(|parsed| {
        Argon2::default()
            .verify_password(password.as_bytes(), &parsed)
            .is_ok()
    });
    real && matches
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_carry_a_checksum_that_catches_a_changed_character() {
        let token = new_token();
        assert_eq!(
            token.len(),
            TOKEN_PREFIX.len() + SECRET_CHARS + CHECKSUM_CHARS
        );
        assert!(is_token(&token));
        assert_ne!(new_token(), token, "each token is new");
        let mut changed: Vec<char> = token.chars().collect();
        let i = TOKEN_PREFIX.len() + 5;
        changed[i] = if changed[i] == 'A' { 'B' } else { 'A' };
        assert!(!is_token(&changed.into_iter().collect::<String>()));
        assert!(!is_token(&token[..token.len() - 1]));
        assert!(!is_token("csdlab_"));
    }

    #[test]
    fn passwords_verify_only_against_their_own_hash() {
        let hash = hash_password("correct horse");
        assert!(hash.starts_with("$argon2id$"));
        assert!(verify_password(Some(&hash), "correct horse"));
        assert!(!verify_password(Some(&hash), "correct horsE"));
        assert!(!verify_password(None, "correct horse"));
        assert_eq!(sha256_hex("abc").len(), 64);
    }
}
