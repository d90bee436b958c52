//! The PostgreSQL implementation. Sessions and login links expire by the database's
//! clock (`csdlab_now_ms()`), which every node shares; user names compare under the
//! schema's `nocase` collation. Each write is one statement (or, for `update_user`, a
//! transaction whose first statement locks the user's row), so nodes writing at once
//! need no lock of their own: `insert_user` leaves the name to its unique index, and a
//! login link is taken by the one `DELETE … RETURNING` that deletes it.

use sqlx::PgPool;

use super::*;
use crate::db::PgDatabase;

/// A token's `expires_ms` as the ISO 8601 text every time column holds (`csdlab_now()`'s
/// format), exact to the millisecond.
macro_rules! token_columns_pg {
    () => {
        token_columns!(
            "to_char(TIMESTAMP 'epoch' + expires_ms * INTERVAL '1 millisecond', \
             'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')"
        )
    };
}

#[derive(Debug, Clone)]
pub struct AccountStore {
    pool: PgPool,
}

impl AccountStore {
    pub fn new(database: &PgDatabase) -> AccountStore {
        AccountStore {
            pool: database.pool.clone(),
        }
    }

    pub async fn count_users(&self) -> StoreResult<i64> {
        Ok(sqlx::query_scalar("SELECT count(*) FROM users")
            .fetch_one(&self.pool)
            .await?)
    }

    pub async fn user(&self, name: &str) -> StoreResult<Option<User>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users WHERE name = $1"
        ))
        .bind(name)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn users(&self) -> StoreResult<Vec<User>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            user_columns!(),
            " FROM users ORDER BY name"
        ))
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn credentials(&self, name: &str) -> StoreResult<Option<Credentials>> {
        Ok(
            sqlx::query_as("SELECT name, role, password_hash FROM users WHERE name = $1")
                .bind(name)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    /// Inserts a user; false if the name is taken (ignoring case). Of two nodes inserting
    /// the same name, the second waits on the unique index and then does nothing.
    pub async fn insert_user(
        &self,
        name: &str,
        role: Role,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        let result = sqlx::query(
            "INSERT INTO users (name, role, password_hash) VALUES ($1, $2, $3) \
             ON CONFLICT (name) DO NOTHING",
        )
        .bind(name)
        .bind(role)
        .bind(password_hash)
        .execute(&self.pool)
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
        let mut tx = self.pool.begin().await?;
        let result = sqlx::query(
            "UPDATE users SET role = coalesce($1, role), \
             password_hash = coalesce($2, password_hash) WHERE name = $3",
        )
        .bind(role)
        .bind(password_hash)
        .bind(name)
        .execute(&mut *tx)
        .await?;
        if password_hash.is_some() {
            sqlx::query("DELETE FROM sessions WHERE user_name = $1")
                .bind(name)
                .execute(&mut *tx)
                .await?;
        }
        tx.commit().await?;
        Ok(result.rows_affected() == 1)
    }

    /// Deletes a user with their sessions, tokens, links and grants; false if absent.
    pub async fn delete_user(&self, name: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM users WHERE name = $1")
            .bind(name)
            .execute(&self.pool)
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
             VALUES ($1, $2, $3, csdlab_now_ms() + $4)",
        )
        .bind(secret_sha256)
        .bind(user)
        .bind(csrf_token)
        .bind(lifetime_ms)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    pub async fn session(&self, secret_sha256: &str) -> StoreResult<Option<SessionRow>> {
        Ok(sqlx::query_as(
            "SELECT users.name, users.role, sessions.csrf_token FROM sessions \
             JOIN users ON users.name = sessions.user_name \
             WHERE sessions.secret_sha256 = $1 AND sessions.expires_ms > csdlab_now_ms()",
        )
        .bind(secret_sha256)
        .fetch_optional(&self.pool)
        .await?)
    }

    pub async fn delete_session(&self, secret_sha256: &str) -> StoreResult<()> {
        sqlx::query(
            "DELETE FROM sessions WHERE secret_sha256 = $1 OR expires_ms <= csdlab_now_ms()",
        )
        .bind(secret_sha256)
        .execute(&self.pool)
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
        Ok(sqlx::query_as(concat!(
            "INSERT INTO tokens (id, user_name, name, secret_sha256, expires_ms) \
             VALUES ($1, $2, $3, $4, $5) RETURNING ",
            token_columns_pg!()
        ))
        .bind(id)
        .bind(user)
        .bind(name)
        .bind(secret_sha256)
        .bind(expires_ms)
        .fetch_one(&self.pool)
        .await?)
    }

    pub async fn token(&self, id: &str) -> StoreResult<Option<Token>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            token_columns_pg!(),
            " FROM tokens WHERE id = $1"
        ))
        .bind(id)
        .fetch_optional(&self.pool)
        .await?)
    }

    /// The user of an unexpired token, and whether its last use was recorded more than
    /// [`TOKEN_USE_RESOLUTION_S`] ago (or never).
    pub async fn token_user(&self, secret_sha256: &str) -> StoreResult<Option<TokenUser>> {
        Ok(sqlx::query_as(
            "SELECT tokens.id AS token_id, users.name, users.role, users.password_hash, \
             (tokens.last_used_at IS NULL OR tokens.last_used_at::timestamptz < \
              clock_timestamp() - make_interval(secs => $2)) AS use_stale \
             FROM tokens JOIN users ON users.name = tokens.user_name \
             WHERE tokens.secret_sha256 = $1 \
             AND (tokens.expires_ms IS NULL OR tokens.expires_ms > csdlab_now_ms())",
        )
        .bind(secret_sha256)
        .bind(f64::from(TOKEN_USE_RESOLUTION_S))
        .fetch_optional(&self.pool)
        .await?)
    }

    /// Records that token `id` was used now.
    pub async fn record_token_use(&self, id: &str) -> StoreResult<()> {
        sqlx::query("UPDATE tokens SET last_used_at = csdlab_now() WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
            .await?;
        Ok(())
    }

    pub async fn tokens_of(&self, user: &str) -> StoreResult<Vec<Token>> {
        Ok(sqlx::query_as(concat!(
            "SELECT ",
            token_columns_pg!(),
            " FROM tokens WHERE user_name = $1 ORDER BY created_at, id"
        ))
        .bind(user)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn delete_token(&self, id: &str) -> StoreResult<bool> {
        let result = sqlx::query("DELETE FROM tokens WHERE id = $1")
            .bind(id)
            .execute(&self.pool)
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
            "INSERT INTO login_links (secret_sha256, user_name, expires_ms) \
             VALUES ($1, $2, csdlab_now_ms() + $3)",
        )
        .bind(secret_sha256)
        .bind(user)
        .bind(lifetime_ms)
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    /// Uses up a login link: its user if it was unused and unexpired. One statement: of
    /// takers on many nodes, the first deletes the row and the others, waiting on its row
    /// lock, find it gone and get nothing.
    pub async fn take_login_link(&self, secret_sha256: &str) -> StoreResult<Option<Credentials>> {
        Ok(sqlx::query_as(
            "WITH taken AS (DELETE FROM login_links WHERE secret_sha256 = $1 \
                            RETURNING user_name, expires_ms) \
             SELECT users.name, users.role, users.password_hash \
             FROM taken JOIN users ON users.name = taken.user_name \
             WHERE taken.expires_ms > csdlab_now_ms()",
        )
        .bind(secret_sha256)
        .fetch_optional(&self.pool)
        .await?)
    }
}
