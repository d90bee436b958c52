//! The SQL of `users`, `sessions`, `tokens` and `login_links`. Secrets are looked up by
//! their hash; a session, token or link past its expiry is as good as absent.

use super::model::{Role, Token, User};
use crate::db::{Backend, on_backend};
use crate::db::{Database, StoreResult};

/// A user with what authenticates them.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct Credentials {
    pub name: String,
    pub role: Role,
    pub password_hash: Option<String>,
}

/// How finely a token's last use is recorded, s: a token in steady use is written once
/// in this time, not with every request.
pub const TOKEN_USE_RESOLUTION_S: u32 = 60;

/// A token's user, and whether its last use is worth recording.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct TokenUser {
    pub token_id: String,
    #[sqlx(flatten)]
    pub credentials: Credentials,
    pub use_stale: bool,
}

/// A session's user and the CSRF token its state changes must carry.
#[derive(Debug, Clone, sqlx::FromRow)]
pub struct SessionRow {
    pub name: String,
    pub role: Role,
    pub csrf_token: String,
}

/// The columns of [`User`] and [`Token`] (macros so that `concat!` can build static SQL);
/// a token's `expires_at` is each backend's SQL for `expires_ms` as ISO 8601 text.
macro_rules! user_columns {
    () => {
        "name, role, created_at, password_hash IS NOT NULL AS has_password"
    };
}

macro_rules! token_columns {
    ($expires_at:literal) => {
        concat!(
            "id, name, user_name AS user, created_at, ",
            $expires_at,
            " AS expires_at, last_used_at"
        )
    };
}

pub(crate) mod postgres;
pub(crate) mod sqlite;

#[derive(Debug, Clone)]
pub struct AccountStore(Backend<sqlite::AccountStore, postgres::AccountStore>);

impl AccountStore {
    pub fn new(database: &Database) -> AccountStore {
        AccountStore(database.map(sqlite::AccountStore::new, postgres::AccountStore::new))
    }

    pub async fn count_users(&self) -> StoreResult<i64> {
        on_backend!(&self.0, store => store.count_users().await)
    }

    pub async fn user(&self, name: &str) -> StoreResult<Option<User>> {
        on_backend!(&self.0, store => store.user(name).await)
    }

    pub async fn users(&self) -> StoreResult<Vec<User>> {
        on_backend!(&self.0, store => store.users().await)
    }

    pub async fn credentials(&self, name: &str) -> StoreResult<Option<Credentials>> {
        on_backend!(&self.0, store => store.credentials(name).await)
    }

    /// Inserts a user; false if the name is taken (ignoring case).
    pub async fn insert_user(
        &self,
        name: &str,
        role: Role,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.insert_user(name, role, password_hash).await)
    }

    /// Changes what is given; false if there is no such user. A new password ends the
    /// user's sessions.
    pub async fn update_user(
        &self,
        name: &str,
        role: Option<Role>,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.update_user(name, role, password_hash).await)
    }

    /// Deletes a user with their sessions, tokens, links and grants; false if absent.
    pub async fn delete_user(&self, name: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.delete_user(name).await)
    }

    pub async fn insert_session(
        &self,
        secret_sha256: &str,
        user: &str,
        csrf_token: &str,
        lifetime_ms: i64,
    ) -> StoreResult<()> {
        on_backend!(&self.0, store => store.insert_session(secret_sha256, user, csrf_token, lifetime_ms).await)
    }

    pub async fn session(&self, secret_sha256: &str) -> StoreResult<Option<SessionRow>> {
        on_backend!(&self.0, store => store.session(secret_sha256).await)
    }

    pub async fn delete_session(&self, secret_sha256: &str) -> StoreResult<()> {
        on_backend!(&self.0, store => store.delete_session(secret_sha256).await)
    }

    pub async fn insert_token(
        &self,
        id: &str,
        user: &str,
        name: &str,
        secret_sha256: &str,
        expires_ms: Option<i64>,
    ) -> StoreResult<Token> {
        on_backend!(&self.0, store => store.insert_token(id, user, name, secret_sha256, expires_ms).await)
    }

    pub async fn token(&self, id: &str) -> StoreResult<Option<Token>> {
        on_backend!(&self.0, store => store.token(id).await)
    }

    /// The user of an unexpired token, and whether its last use was recorded more than
    /// [`TOKEN_USE_RESOLUTION_S`] ago (or never). A read: a request with a token does not
    /// wait for the writer.
    pub async fn token_user(&self, secret_sha256: &str) -> StoreResult<Option<TokenUser>> {
        on_backend!(&self.0, store => store.token_user(secret_sha256).await)
    }

    /// Records that token `id` was used now.
    pub async fn record_token_use(&self, id: &str) -> StoreResult<()> {
        on_backend!(&self.0, store => store.record_token_use(id).await)
    }

    pub async fn tokens_of(&self, user: &str) -> StoreResult<Vec<Token>> {
        on_backend!(&self.0, store => store.tokens_of(user).await)
    }

    pub async fn delete_token(&self, id: &str) -> StoreResult<bool> {
        on_backend!(&self.0, store => store.delete_token(id).await)
    }

    pub async fn insert_login_link(
        &self,
        secret_sha256: &str,
        user: &str,
        lifetime_ms: i64,
    ) -> StoreResult<()> {
        on_backend!(&self.0, store => store.insert_login_link(secret_sha256, user, lifetime_ms).await)
    }

    /// Uses up a login link: its user if it was unused and unexpired.
    pub async fn take_login_link(&self, secret_sha256: &str) -> StoreResult<Option<Credentials>> {
        on_backend!(&self.0, store => store.take_login_link(secret_sha256).await)
    }
}
