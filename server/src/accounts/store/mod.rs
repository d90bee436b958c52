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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::testing;
    use std::sync::Arc;

    const HOUR_MS: i64 = 3_600_000;
    /// 2100-01-01T00:00:00.123Z.
    const FAR_MS: i64 = 4_102_444_800_123;

    #[tokio::test]
    async fn a_user_is_one_name_ignoring_case_and_a_new_password_ends_their_sessions() {
        for database in testing::databases("users").await {
            let store = AccountStore::new(&database);
            assert!(
                store
                    .insert_user("Ada", Role::Admin, Some("h1"))
                    .await
                    .unwrap()
            );
            assert!(!store.insert_user("ADA", Role::Viewer, None).await.unwrap());
            assert!(store.insert_user("bob", Role::Viewer, None).await.unwrap());
            assert_eq!(store.count_users().await.unwrap(), 2);
            let ada = store.user("ada").await.unwrap().unwrap();
            assert_eq!(
                (ada.name.as_str(), ada.role, ada.has_password),
                ("Ada", Role::Admin, true)
            );
            assert!(!store.user("bob").await.unwrap().unwrap().has_password);
            let names: Vec<_> = store
                .users()
                .await
                .unwrap()
                .into_iter()
                .map(|u| u.name)
                .collect();
            assert_eq!(names, ["Ada", "bob"]);

            store
                .insert_session("s1", "Ada", "csrf", HOUR_MS)
                .await
                .unwrap();
            store.insert_session("s0", "Ada", "csrf", -1).await.unwrap();
            let session = store.session("s1").await.unwrap().unwrap();
            assert_eq!(
                (
                    session.name.as_str(),
                    session.role,
                    session.csrf_token.as_str()
                ),
                ("Ada", Role::Admin, "csrf")
            );
            assert!(store.session("s0").await.unwrap().is_none(), "expired");
            // A new role keeps the sessions; a new password ends them.
            assert!(
                store
                    .update_user("ADA", Some(Role::Editor), None)
                    .await
                    .unwrap()
            );
            assert_eq!(
                store.session("s1").await.unwrap().unwrap().role,
                Role::Editor
            );
            assert!(store.update_user("ada", None, Some("h2")).await.unwrap());
            assert!(store.session("s1").await.unwrap().is_none());
            let credentials = store.credentials("ADA").await.unwrap().unwrap();
            assert_eq!(
                (credentials.role, credentials.password_hash.as_deref()),
                (Role::Editor, Some("h2"))
            );
            assert!(
                !store
                    .update_user("nobody", Some(Role::Admin), None)
                    .await
                    .unwrap()
            );

            store
                .insert_session("s2", "bob", "c", HOUR_MS)
                .await
                .unwrap();
            store.delete_session("s2").await.unwrap();
            assert!(store.session("s2").await.unwrap().is_none());
            assert!(store.delete_user("BOB").await.unwrap());
            assert!(!store.delete_user("bob").await.unwrap());
            assert_eq!(store.count_users().await.unwrap(), 1);
        }
    }

    #[tokio::test]
    async fn a_token_serves_until_it_expires_and_its_use_is_recorded_once_a_minute() {
        for database in testing::databases("tokens").await {
            let store = AccountStore::new(&database);
            store.insert_user("ada", Role::Editor, None).await.unwrap();
            let token = store
                .insert_token("t1", "ada", "ci", "sha1", Some(FAR_MS))
                .await
                .unwrap();
            assert_eq!(
                (token.id.as_str(), token.name.as_str(), token.user.as_str()),
                ("t1", "ci", "ada")
            );
            assert_eq!(
                token.expires_at.as_deref(),
                Some("2100-01-01T00:00:00.123Z")
            );
            assert_eq!(token.last_used_at, None);
            assert_eq!(token.created_at.len(), "2026-01-01T00:00:00.000Z".len());
            store
                .insert_token("t2", "ada", "old", "sha2", Some(1))
                .await
                .unwrap();
            store
                .insert_token("t3", "ada", "ever", "sha3", None)
                .await
                .unwrap();

            let user = store.token_user("sha1").await.unwrap().unwrap();
            assert_eq!(
                (user.token_id.as_str(), user.credentials.name.as_str()),
                ("t1", "ada")
            );
            assert!(user.use_stale, "never recorded");
            store.record_token_use("t1").await.unwrap();
            assert!(!store.token_user("sha1").await.unwrap().unwrap().use_stale);
            assert!(
                store
                    .token("t1")
                    .await
                    .unwrap()
                    .unwrap()
                    .last_used_at
                    .is_some()
            );
            assert!(store.token_user("sha2").await.unwrap().is_none(), "expired");
            let forever = store.token("t3").await.unwrap().unwrap();
            assert_eq!(forever.expires_at, None);
            assert!(store.token_user("sha3").await.unwrap().is_some());

            let ids: Vec<_> = store
                .tokens_of("ada")
                .await
                .unwrap()
                .into_iter()
                .map(|t| t.id)
                .collect();
            assert_eq!(ids, ["t1", "t2", "t3"]);
            assert!(store.delete_token("t1").await.unwrap());
            assert!(!store.delete_token("t1").await.unwrap());
            assert!(store.delete_user("ada").await.unwrap());
            assert!(
                store.token("t3").await.unwrap().is_none(),
                "deleted with its user"
            );
        }
    }

    #[tokio::test]
    async fn a_login_link_is_taken_once_and_not_at_all_once_expired() {
        for database in testing::databases("login_links").await {
            let store = AccountStore::new(&database);
            store
                .insert_user("ada", Role::Viewer, Some("h"))
                .await
                .unwrap();
            store.insert_login_link("l1", "ada", HOUR_MS).await.unwrap();
            store.insert_login_link("l0", "ada", -1).await.unwrap();
            let taken = store.take_login_link("l1").await.unwrap().unwrap();
            assert_eq!((taken.name.as_str(), taken.role), ("ada", Role::Viewer));
            assert_eq!(taken.password_hash.as_deref(), Some("h"));
            assert!(store.take_login_link("l1").await.unwrap().is_none());
            assert!(store.take_login_link("l0").await.unwrap().is_none());
            assert!(store.take_login_link("nothing").await.unwrap().is_none());
        }
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 4)]
    async fn a_login_link_is_taken_by_exactly_one_of_eight_concurrent_takers() {
        const TAKERS: usize = 8;
        let database = testing::postgres("login_link_race", 12).await;
        let store = AccountStore::new(&database);
        store.insert_user("ada", Role::Viewer, None).await.unwrap();
        for round in 0..20 {
            let secret = format!("link{round}");
            store
                .insert_login_link(&secret, "ada", HOUR_MS)
                .await
                .unwrap();
            let start = Arc::new(tokio::sync::Barrier::new(TAKERS));
            let takers: Vec<_> = (0..TAKERS)
                .map(|_| {
                    let (store, start, secret) = (store.clone(), start.clone(), secret.clone());
                    tokio::spawn(async move {
                        start.wait().await;
                        store.take_login_link(&secret).await.unwrap()
                    })
                })
                .collect();
            let mut users = Vec::new();
            for taker in takers {
                users.extend(taker.await.unwrap().map(|c| c.name));
            }
            assert_eq!(users, ["ada"], "round {round}");
        }
    }
}
