//! The SQLite implementation.

use crate::db::{SqliteDatabase, StoreResult, now_ms};
use sqlx::SqlitePool;

use super::*;

/// A token's `expires_ms` as the ISO 8601 text every time column holds.
macro_rules! token_columns_sqlite {
    () => {
        token_columns!(
            "CASE WHEN expires_ms IS NULL THEN NULL \
             ELSE strftime('%Y-%m-%dT%H:%M:%fZ', expires_ms / 1000.0, 'unixepoch') END"
        )
    };
}

#[derive(Debug, Clone)]
pub struct AccountStore {
    /// Writes, and reads inside a write transaction.
    writer: SqlitePool,
    /// Plain reads.
    reader: SqlitePool,
}

impl AccountStore {
    pub fn new(database: &SqliteDatabase) -> AccountStore {
        AccountStore {
            writer: database.writer.clone(),
            reader: database.reader.clone(),
        }
    }

    pub async fn count_users(&self) -> StoreResult<i64> {
        Ok(sqlx::query_scalar("SELECT count(*) FROM users")
            .fetch_one(&self.reader)
            .await?)
    }

    pub async fn user(&self, name: &str) -> StoreResult<Option<User>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users WHERE name = ?"
        ))
        .bind(name)
        .fetch_optional(&self.reader)
        .await?)
    }

    pub async fn users(&self) -> StoreResult<Vec<User>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users ORDER BY name"
        ))
        .fetch_all(&self.reader)
        .await?)
    }

    pub async fn credentials(&self, name: &str) -> StoreResult<Option<Credentials>> {
        Ok(
            sqlx::query_as("SELECT name, role, password_hash FROM users WHERE name = ?")
                .bind(name)
                .fetch_optional(&self.reader)
                .await?,
        )
    }

    /// Inserts a user; false if the name is taken (ignoring case).
    pub async fn insert_user(
        &self,
        name: &str,
        role: Role,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        let result = sqlx::query(
            "INSERT INTO users (name, role, password_hash) VALUES (?, ?, ?) \
             ON CONFLICT (name) DO NOTHING",
        )
        .bind(name)
        .bind(role)
        .bind(password_hash)
        .execute(&self.writer)
        .await?;
        Ok(result.rows_affected() == 1)
    }

    /// Changes what is given; false if there is no such user. A new password ends the
    /// user's sessions.
    pub async fn update_user(
        &self,
        name: &str,
        role: Option<Role>,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        let mut tx = self.writer.begin_with("BEGIN IMMEDIATE").await?;
        let result = sqlx::query(
            "UPDATE users SET role = coalesce(?, role), \
             password_hash = coalesce(?, password_hash) WHERE name = ?",
        )
        .bind(role)
        .bind(password_hash)
        .bind(name)
        .execute(&mut *tx)
        .await?;
        if password_hash.is_some() {
            // `name` may differ from the stored name in case; sessions hold the stored one.
            sqlx::query(
                "DELETE FROM sessions WHERE user_name = (SELECT name FROM users WHERE name = ?)",
            )
            .bind(name)
            .execute(&mut *tx)
            .await?;
        }
        tx.commit().await?;
        Ok(result.rows_affected() == 1)
    }

    /// Deletes a user with their sessions, tokens, links and grants; false if absent.
    pub async fn delete_user(&self, name: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM users WHERE name = ?")
            .bind(name)
            .execute(&self.writer)
            .await?;
        Ok(result.rows_affected() == 1)
    }

    pub async fn insert_session(
        &self,
        secret_sha256: &str,
        user: &str,
        csrf_token: &str,
        lifetime_ms: i64,
    ) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO sessions (secret_sha256, user_name, csrf_token, expires_ms) \
             VALUES (?, ?, ?, ?)",
        )
        .bind(secret_sha256)
        .bind(user)
        .bind(csrf_token)
        .bind(now_ms() + lifetime_ms)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    pub async fn session(&self, secret_sha256: &str) -> StoreResult<Option<SessionRow>> {
        Ok(sqlx::query_as(
            "SELECT users.name, users.role, sessions.csrf_token FROM sessions \
             JOIN users ON users.name = sessions.user_name \
             WHERE sessions.secret_sha256 = ? AND sessions.expires_ms > ?",
        )
        .bind(secret_sha256)
        .bind(now_ms())
        .fetch_optional(&self.reader)
        .await?)
    }

    pub async fn delete_session(&self, secret_sha256: &str) -> StoreResult<()> {
        sqlx::query("DELETE FROM sessions WHERE secret_sha256 = ? OR expires_ms <= ?")
            .bind(secret_sha256)
            .bind(now_ms())
            .execute(&self.writer)
            .await?;
        Ok(())
    }

    pub async fn insert_token(
        &self,
        id: &str,
        user: &str,
        name: &str,
        secret_sha256: &str,
        expires_ms: Option<i64>,
    ) -> StoreResult<Token> {
        sqlx::query(
            "INSERT INTO tokens (id, user_name, name, secret_sha256, expires_ms) \
             VALUES (?, ?, ?, ?, ?)",
        )
        .bind(id)
        .bind(user)
        .bind(name)
        .bind(secret_sha256)
        .bind(expires_ms)
        .execute(&self.writer)
        .await?;
        Ok(self.token(id).await?.expect("the token just inserted"))
    }

    pub async fn token(&self, id: &str) -> StoreResult<Option<Token>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            token_columns_sqlite!(),
            " FROM tokens WHERE id = ?"
        ))
        .bind(id)
        .fetch_optional(&self.reader)
        .await?)
    }

    /// The user of an unexpired token, and whether its last use was recorded more than
    /// [`TOKEN_USE_RESOLUTION_S`] ago (or never). A read: a request with a token does not
    /// wait for the writer.
    pub async fn token_user(&self, secret_sha256: &str) -> StoreResult<Option<TokenUser>> {
        Ok(sqlx::query_as(
            "SELECT tokens.id AS token_id, users.name, users.role, users.password_hash, \
             (tokens.last_used_at IS NULL OR tokens.last_used_at < \
              strftime('%Y-%m-%dT%H:%M:%fZ', 'now', ?2)) AS use_stale \
             FROM tokens JOIN users ON users.name = tokens.user_name \
             WHERE tokens.secret_sha256 = ?1 \
             AND (tokens.expires_ms IS NULL OR tokens.expires_ms > ?3)",
        )
        .bind(secret_sha256)
        .bind(format!("-{TOKEN_USE_RESOLUTION_S} seconds"))
        .bind(now_ms())
        .fetch_optional(&self.reader)
        .await?)
    }

    /// Records that token `id` was used now.
    pub async fn record_token_use(&self, id: &str) -> StoreResult<()> {
        sqlx::query(
            "UPDATE tokens SET last_used_at = strftime('%Y-%m-%dT%H:%M:%fZ', 'now') WHERE id = ?",
        )
        .bind(id)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    pub async fn tokens_of(&self, user: &str) -> StoreResult<Vec<Token>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            token_columns_sqlite!(),
            " FROM tokens WHERE user_name = ? ORDER BY created_at, id"
        ))
        .bind(user)
        .fetch_all(&self.reader)
        .await?)
    }

    pub async fn delete_token(&self, id: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM tokens WHERE id = ?")
            .bind(id)
            .execute(&self.writer)
            .await?;
        Ok(result.rows_affected() == 1)
    }

    pub async fn insert_login_link(
        &self,
        secret_sha256: &str,
        user: &str,
        lifetime_ms: i64,
    ) -> StoreResult<()> {
        sqlx::query(
            "INSERT INTO login_links (secret_sha256, user_name, expires_ms) VALUES (?, ?, ?)",
        )
        .bind(secret_sha256)
        .bind(user)
        .bind(now_ms() + lifetime_ms)
        .execute(&self.writer)
        .await?;
        Ok(())
    }

    /// Uses up a login link: its user if it was unused and unexpired.
    pub async fn take_login_link(&self, secret_sha256: &str) -> StoreResult<Option<Credentials>> {
        let user: Option<(String, i64)> = sqlx::query_as(
            "DELETE FROM login_links WHERE secret_sha256 = ? RETURNING user_name, expires_ms",
        )
        .bind(secret_sha256)
        .fetch_optional(&self.writer)
        .await?;
        match user {
            Some((user, expires_ms)) if expires_ms > now_ms() => self.credentials(&user).await,
            _ => Ok(None),
        }
    }
}
