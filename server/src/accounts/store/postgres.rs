//! The PostgreSQL implementation.

use sqlx::PgPool;

use super::*;
use crate::db::{PgDatabase, PgRoom};

#[derive(Debug, Clone)]
#[allow(dead_code)] // until its SQL is written (issue 16)
pub struct AccountStore {
    pool: PgPool,
    room: PgRoom,
}

impl AccountStore {
    pub fn new(database: &PgDatabase) -> AccountStore {
        AccountStore {
            pool: database.pool.clone(),
            room: database.room.clone(),
        }
    }

    pub async fn count_users(&self) -> StoreResult<i64> {
        todo!("PostgreSQL: AccountStore::count_users")
    }

    pub async fn user(&self, name: &str) -> StoreResult<Option<User>> {
        let _ = (name,);
        todo!("PostgreSQL: AccountStore::user")
    }

    pub async fn users(&self) -> StoreResult<Vec<User>> {
        todo!("PostgreSQL: AccountStore::users")
    }

    pub async fn credentials(&self, name: &str) -> StoreResult<Option<Credentials>> {
        let _ = (name,);
        todo!("PostgreSQL: AccountStore::credentials")
    }

    pub async fn insert_user(
        &self,
        name: &str,
        role: Role,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        let _ = (name, role, password_hash);
        todo!("PostgreSQL: AccountStore::insert_user")
    }

    pub async fn update_user(
        &self,
        name: &str,
        role: Option<Role>,
        password_hash: Option<&str>,
    ) -> StoreResult<bool> {
        let _ = (name, role, password_hash);
        todo!("PostgreSQL: AccountStore::update_user")
    }

    pub async fn delete_user(&self, name: &str) -> StoreResult<bool> {
        let _ = (name,);
        todo!("PostgreSQL: AccountStore::delete_user")
    }

    pub async fn insert_session(
        &self,
        secret_sha256: &str,
        user: &str,
        csrf_token: &str,
        lifetime_ms: i64,
    ) -> StoreResult<()> {
        let _ = (secret_sha256, user, csrf_token, lifetime_ms);
        todo!("PostgreSQL: AccountStore::insert_session")
    }

    pub async fn session(&self, secret_sha256: &str) -> StoreResult<Option<SessionRow>> {
        let _ = (secret_sha256,);
        todo!("PostgreSQL: AccountStore::session")
    }

    pub async fn delete_session(&self, secret_sha256: &str) -> StoreResult<()> {
        let _ = (secret_sha256,);
        todo!("PostgreSQL: AccountStore::delete_session")
    }

    pub async fn insert_token(
        &self,
        id: &str,
        user: &str,
        name: &str,
        secret_sha256: &str,
        expires_ms: Option<i64>,
    ) -> StoreResult<Token> {
        let _ = (id, user, name, secret_sha256, expires_ms);
        todo!("PostgreSQL: AccountStore::insert_token")
    }

    pub async fn token(&self, id: &str) -> StoreResult<Option<Token>> {
        let _ = (id,);
        todo!("PostgreSQL: AccountStore::token")
    }

    pub async fn token_user(&self, secret_sha256: &str) -> StoreResult<Option<TokenUser>> {
        let _ = (secret_sha256,);
        todo!("PostgreSQL: AccountStore::token_user")
    }

    pub async fn record_token_use(&self, id: &str) -> StoreResult<()> {
        let _ = (id,);
        todo!("PostgreSQL: AccountStore::record_token_use")
    }

    pub async fn tokens_of(&self, user: &str) -> StoreResult<Vec<Token>> {
        let _ = (user,);
        todo!("PostgreSQL: AccountStore::tokens_of")
    }

    pub async fn delete_token(&self, id: &str) -> StoreResult<bool> {
        let _ = (id,);
        todo!("PostgreSQL: AccountStore::delete_token")
    }

    pub async fn insert_login_link(
        &self,
        secret_sha256: &str,
        user: &str,
        lifetime_ms: i64,
    ) -> StoreResult<()> {
        let _ = (secret_sha256, user, lifetime_ms);
        todo!("PostgreSQL: AccountStore::insert_login_link")
    }

    pub async fn take_login_link(&self, secret_sha256: &str) -> StoreResult<Option<Credentials>> {
        let _ = (secret_sha256,);
        todo!("PostgreSQL: AccountStore::take_login_link")
    }
}
