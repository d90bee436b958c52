//! Users, roles and the principal of a request.

use serde::{Deserialize, Serialize};
use sim_core::{Checker, FieldError};
use utoipa::ToSchema;

/// Longest accepted user name, characters.
pub const MAX_USER_CHARS: usize = 64;
/// Longest accepted token name, characters.
pub const MAX_TOKEN_NAME_CHARS: usize = 100;
/// Longest accepted password, characters (Argon2 takes any length; this bounds the work).
pub const MAX_PASSWORD_CHARS: usize = 1024;
/// The principal of every request under `--auth none`.
pub const LOCAL_USER: &str = "local";
/// Who the audit log says acted when the command line did: whoever could open the
/// database file.
pub const COMMAND_LINE: &str = "command-line";

/// Org-wide roles, each allowed what the one before it is and more.
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    sqlx::Type,
    ToSchema,
    clap::ValueEnum,
)]
#[serde(rename_all = "lowercase")]
#[sqlx(rename_all = "lowercase")]
#[sqlx(type_name = "text")]
pub enum Role {
    /// Reads what they may see.
    Viewer,
    /// Submits jobs, creates scenarios, changes what they own or were granted.
    Editor,
    /// Everything, users included.
    Admin,
}

impl Role {
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Viewer => "viewer",
            Role::Editor => "editor",
            Role::Admin => "admin",
        }
    }
}

/// How a request proved who it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Authentication {
    /// A session cookie; its state changes must carry this CSRF token.
    Session {
        csrf_token: String,
    },
    Token,
    /// `--auth none`: one person on one machine.
    None,
}

/// Who a request acts for, and from where.
#[derive(Debug, Clone)]
pub struct Principal {
    pub user: String,
    pub role: Role,
    pub authentication: Authentication,
    /// The client's address, for the audit log.
    pub address: String,
}

/// What a principal may not do, said so that they know what is missing.
#[derive(Debug, Clone, thiserror::Error)]
#[error("{0}")]
pub struct Forbidden(pub String);

impl Principal {
    /// The command line, acting with `role` (and `user`'s name where it acts for one).
    pub fn system(user: &str, role: Role) -> Principal {
        Principal {
            user: user.to_string(),
            role,
            authentication: Authentication::None,
            address: "command line".to_string(),
        }
    }

    pub fn is_admin(&self) -> bool {
        self.role == Role::Admin
    }

    /// Ok if the principal's role is at least `role`.
    pub fn require(&self, role: Role, to: &str) -> Result<(), Forbidden> {
        if self.role >= role {
            Ok(())
        } else {
            Err(Forbidden(format!(
                "{to} needs the {} role; {} has the {} role",
                role.as_str(),
                self.user,
                self.role.as_str()
            )))
        }
    }
}

/// A user name: 1 to 64 characters of letters, digits, `.`, `_`, `-` and `@`.
pub fn check_user_name(c: &mut Checker, field: &str, name: &str) {
    let allowed = |ch: char| ch.is_ascii_alphanumeric() || matches!(ch, '.' | '_' | '-' | '@');
    if name.is_empty() {
        c.push(field, "required: a user name");
    } else if c.max_chars(field, name, MAX_USER_CHARS) && !name.chars().all(allowed) {
        c.push(
            field,
            "may hold only letters, digits, '.', '_', '-' and '@'",
        );
    }
}

/// A user as served.
#[derive(Debug, Clone, Serialize, sqlx::FromRow, ToSchema)]
pub struct User {
    pub name: String,
    pub role: Role,
    pub created_at: String,
    /// Whether the user can sign in with a password (else tokens and login links only).
    pub has_password: bool,
}

/// `POST /api/v1/users`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewUser {
    #[schema(min_length = 1, max_length = 64, pattern = "^[A-Za-z0-9._@-]+$")]
    pub name: String,
    pub role: Role,
    #[schema(min_length = 8, max_length = 1024)]
    pub password: Option<String>,
}

/// `PATCH /api/v1/users/{name}`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct UserChange {
    pub role: Option<Role>,
    #[schema(min_length = 8, max_length = 1024)]
    pub password: Option<String>,
}

impl NewUser {
    pub fn check(&self) -> Result<(), Vec<FieldError>> {
        let mut c = Checker::new();
        check_user_name(&mut c, "name", &self.name);
        if let Some(password) = &self.password {
            check_password(&mut c, "password", password);
        }
        c.into_result(())
    }
}

impl UserChange {
    pub fn check(&self) -> Result<(), Vec<FieldError>> {
        let mut c = Checker::new();
        if let Some(password) = &self.password {
            check_password(&mut c, "password", password);
        }
        c.into_result(())
    }
}

pub fn check_password(c: &mut Checker, field: &str, password: &str) {
    if password.chars().count() < 8 {
        c.push(field, "must be at least 8 characters");
    } else {
        c.max_chars(field, password, MAX_PASSWORD_CHARS);
    }
}

/// `POST /api/v1/login`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct Login {
    pub user: String,
    pub password: String,
}

/// An API token as listed (never its secret).
#[derive(Debug, Clone, Serialize, sqlx::FromRow, ToSchema)]
pub struct Token {
    pub id: String,
    pub name: String,
    pub user: String,
    pub created_at: String,
    /// RFC 3339 UTC; null: it does not expire.
    pub expires_at: Option<String>,
    /// RFC 3339 UTC, to the minute: a use within a minute of the last one recorded is not
    /// recorded again.
    pub last_used_at: Option<String>,
}

/// `POST /api/v1/tokens`.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewToken {
    /// What the token is for, e.g. `ci`.
    /// One line, not blank, without the characters [`crate::text`] refuses.
    #[schema(
        min_length = 1,
        max_length = 100,
        pattern = r"^[^\x00-\x1F\x7F-\x9F\u061C\u200B-\u200F\u202A-\u202E\u2060\u2066-\u2069\uFEFF]*[^\s\x00-\x1F\x7F-\x9F\u061C\u200B-\u200F\u202A-\u202E\u2060\u2066-\u2069\uFEFF][^\x00-\x1F\x7F-\x9F\u061C\u200B-\u200F\u202A-\u202E\u2060\u2066-\u2069\uFEFF]*$"
    )]
    pub name: String,
    /// Days until it expires; absent: never.
    #[schema(minimum = 0, maximum = 3650)]
    pub expires_in_days: Option<u32>,
}

impl NewToken {
    pub fn check(&self) -> Result<(), Vec<FieldError>> {
        let mut c = Checker::new();
        let name = self.name.trim();
        if name.is_empty() {
            c.push("name", "required: what the token is for");
        } else {
            crate::text::check_line(&mut c, "name", name, MAX_TOKEN_NAME_CHARS);
        }
        if self.expires_in_days.is_some_and(|days| days > 3650) {
            c.push("expires_in_days", "must be at most 3650 days");
        }
        c.into_result(())
    }
}

/// A token just made: the listing fields and, this once, its secret.
#[derive(Debug, Serialize, ToSchema)]
pub struct CreatedToken {
    #[serde(flatten)]
    pub token: Token,
    /// The secret: shown only in this answer, stored only as a hash.
    #[serde(rename = "token")]
    pub secret: String,
}
