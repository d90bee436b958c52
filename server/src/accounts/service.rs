//! The rules of accounts: who a request is, logging in and out, tokens, users.

use sim_core::FieldError;

use super::model::{
    Authentication, CreatedToken, Forbidden, Login, NewToken, NewUser, Principal, Role, Token,
    User, UserChange,
};
use super::secrets::{
    hash_password, is_token, new_token, random_secret, sha256_hex, verify_password,
};
use super::store::{AccountStore, Credentials};
use crate::audit::Audit;
use crate::db::{StoreError, now_ms};

/// How long a session lasts.
const SESSION_MS: i64 = 7 * 24 * 3600 * 1000;
/// How long a one-time login link is good for.
pub const LOGIN_LINK_MS: i64 = 15 * 60 * 1000;
const DAY_MS: i64 = 24 * 3600 * 1000;
/// The user the first start creates.
pub const FIRST_ADMIN: &str = "admin";

#[derive(Debug, thiserror::Error)]
pub enum AccountError {
    /// The request proves no identity; the reason is for the client.
    #[error("{0}")]
    Unauthenticated(&'static str),
    #[error(transparent)]
    Forbidden(#[from] Forbidden),
    #[error("{0}")]
    NotFound(String),
    #[error("{0}")]
    Conflict(String),
    #[error("the request has invalid fields")]
    Invalid(Vec<FieldError>),
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// A session just opened: the cookie's secret and who it is for.
pub struct OpenedSession {
    pub secret: String,
    pub principal: Principal,
}

#[derive(Debug, Clone)]
pub struct AccountService {
    store: AccountStore,
    audit: Audit,
}

/// The Argon2id hash of a password, if one is given, computed off the async runtime.
async fn hashed(password: Option<String>) -> Result<Option<String>, StoreError> {
    let Some(password) = password else {
        return Ok(None);
    };
    tokio::task::spawn_blocking(move || hash_password(&password))
        .await
        .map(Some)
        .map_err(|e| StoreError::Corrupt(format!("hashing a password failed: {e}")))
}

fn principal(user: Credentials, authentication: Authentication, address: &str) -> Principal {
    Principal {
        user: user.name,
        role: user.role,
        authentication,
        address: address.to_string(),
    }
}

impl AccountService {
    pub fn new(store: AccountStore, audit: Audit) -> AccountService {
        AccountService { store, audit }
    }

    /// On a database with no user: creates `admin` (no password) and returns the secret
    /// of a one-time login link for it.
    pub async fn bootstrap(&self) -> Result<Option<String>, AccountError> {
        if self.store.count_users().await? > 0 {
            return Ok(None);
        }
        self.store
            .insert_user(FIRST_ADMIN, Role::Admin, None)
            .await?;
        self.login_link(FIRST_ADMIN).await.map(Some)
    }

    /// The secret of a new one-time login link for `user`.
    pub async fn login_link(&self, user: &str) -> Result<String, AccountError> {
        let user = self
            .store
            .credentials(user)
            .await?
            .ok_or_else(|| AccountError::NotFound(format!("there is no user {user}")))?;
        let secret = random_secret();
        self.store
            .insert_login_link(&sha256_hex(&secret), &user.name, LOGIN_LINK_MS)
            .await?;
        Ok(secret)
    }

    /// The principal of an `Authorization: Bearer` token.
    pub async fn by_token(&self, token: &str, address: &str) -> Result<Principal, AccountError> {
        if !is_token(token) {
            return Err(AccountError::Unauthenticated(
                "the bearer token is not a csdlab token",
            ));
        }
        let user = self.store.token_user(&sha256_hex(token)).await?.ok_or(
            AccountError::Unauthenticated("the bearer token is unknown, revoked or expired"),
        )?;
        if user.use_stale {
            // Off the request: its answer does not wait for the writer.
            let (store, id) = (self.store.clone(), user.token_id);
            tokio::spawn(async move {
                if let Err(error) = store.record_token_use(&id).await {
                    tracing::warn!(token = id, %error, "cannot record a token's use");
                }
            });
        }
        Ok(principal(user.credentials, Authentication::Token, address))
    }

    /// The principal of a session cookie's secret.
    pub async fn by_session(&self, secret: &str, address: &str) -> Result<Principal, AccountError> {
        let session =
            self.store
                .session(&sha256_hex(secret))
                .await?
                .ok_or(AccountError::Unauthenticated(
                    "the session has ended; sign in again",
                ))?;
        Ok(Principal {
            user: session.name,
            role: session.role,
            authentication: Authentication::Session {
                csrf_token: session.csrf_token,
            },
            address: address.to_string(),
        })
    }

    async fn open_session(
        &self,
        user: Credentials,
        address: &str,
    ) -> Result<OpenedSession, AccountError> {
        let secret = random_secret();
        let csrf_token = random_secret();
        self.store
            .insert_session(&sha256_hex(&secret), &user.name, &csrf_token, SESSION_MS)
            .await?;
        let principal = principal(user, Authentication::Session { csrf_token }, address);
        self.audit.record(&principal, "login", None, None).await?;
        Ok(OpenedSession { secret, principal })
    }

    /// Signs in with a password.
    pub async fn login(&self, login: Login, address: &str) -> Result<OpenedSession, AccountError> {
        let user = self.store.credentials(&login.user).await?;
        let hash = user.as_ref().and_then(|u| u.password_hash.clone());
        let password = login.password;
        let verified =
            tokio::task::spawn_blocking(move || verify_password(hash.as_deref(), &password))
                .await
                .unwrap_or(false);
        match user {
            Some(user) if verified => self.open_session(user, address).await,
            _ => {
                self.audit
                    .record_as(&login.user, address, "login.failed", None, None)
                    .await?;
                Err(AccountError::Unauthenticated("wrong user or password"))
            }
        }
    }

    /// Signs in with a one-time login link, using it up.
    pub async fn login_with_link(
        &self,
        secret: &str,
        address: &str,
    ) -> Result<OpenedSession, AccountError> {
        let user = self
            .store
            .take_login_link(&sha256_hex(secret))
            .await?
            .ok_or(AccountError::Unauthenticated(
                "this login link is not valid: it was used, has expired, or never existed",
            ))?;
        self.open_session(user, address).await
    }

    /// Ends the session whose cookie secret is `secret`.
    pub async fn logout(&self, principal: &Principal, secret: &str) -> Result<(), AccountError> {
        self.store.delete_session(&sha256_hex(secret)).await?;
        self.audit.record(principal, "logout", None, None).await?;
        Ok(())
    }

    /// Whose tokens `principal` asks for: their own, or (admins) `user`'s.
    fn token_owner<'a>(
        principal: &'a Principal,
        user: Option<&'a str>,
    ) -> Result<&'a str, Forbidden> {
        match user {
            Some(user) if !user.eq_ignore_ascii_case(&principal.user) => {
                principal.require(Role::Admin, "another user's tokens")?;
                Ok(user)
            }
            _ => Ok(&principal.user),
        }
    }

    pub async fn tokens(
        &self,
        principal: &Principal,
        user: Option<&str>,
    ) -> Result<Vec<Token>, AccountError> {
        let owner = Self::token_owner(principal, user)?;
        Ok(self.store.tokens_of(owner).await?)
    }

    /// A new token for the principal's own user; its secret is in the answer only.
    pub async fn create_token(
        &self,
        principal: &Principal,
        request: NewToken,
    ) -> Result<CreatedToken, AccountError> {
        request.check().map_err(AccountError::Invalid)?;
        let created = self
            .insert_token(
                &principal.user,
                request.name.trim(),
                request.expires_in_days,
            )
            .await?;
        self.audit
            .record(
                principal,
                "token.create",
                Some(&created.token.id),
                Some(&created.token.name),
            )
            .await?;
        Ok(created)
    }

    async fn insert_token(
        &self,
        user: &str,
        name: &str,
        expires_in_days: Option<u32>,
    ) -> Result<CreatedToken, AccountError> {
        let secret = new_token();
        let id = uuid::Uuid::now_v7().to_string();
        let expires_ms = expires_in_days.map(|days| now_ms() + i64::from(days) * DAY_MS);
        let token = self
            .store
            .insert_token(&id, user, name, &sha256_hex(&secret), expires_ms)
            .await?;
        Ok(CreatedToken { token, secret })
    }

    /// `csdlab token create`: a token for `user`, who is created with `role` if absent.
    pub async fn create_token_for(
        &self,
        user: &str,
        role: Role,
        name: &str,
        expires_in_days: Option<u32>,
    ) -> Result<CreatedToken, AccountError> {
        let mut c = sim_core::Checker::new();
        super::model::check_user_name(&mut c, "--user", user);
        c.into_result(()).map_err(AccountError::Invalid)?;
        if self.store.insert_user(user, role, None).await? {
            let actor = Principal::system(user, role);
            self.audit
                .record(&actor, "user.create", Some(user), Some(role.as_str()))
                .await?;
        }
        let created = self.insert_token(user, name, expires_in_days).await?;
        let actor = Principal::system(user, role);
        self.audit
            .record(&actor, "token.create", Some(&created.token.id), Some(name))
            .await?;
        Ok(created)
    }

    /// Revokes a token: its owner or an admin.
    pub async fn revoke_token(&self, principal: &Principal, id: &str) -> Result<(), AccountError> {
        let missing = || AccountError::NotFound(format!("there is no token {id}"));
        let token = self.store.token(id).await?.ok_or_else(missing)?;
        if !token.user.eq_ignore_ascii_case(&principal.user) && !principal.is_admin() {
            // Another user's token is not even there for a non-admin.
            return Err(missing());
        }
        self.store.delete_token(id).await?;
        self.audit
            .record(principal, "token.revoke", Some(id), Some(&token.name))
            .await?;
        Ok(())
    }

    pub async fn users(&self, principal: &Principal) -> Result<Vec<User>, AccountError> {
        principal.require(Role::Admin, "listing users")?;
        Ok(self.store.users().await?)
    }

    /// Adds a user: admins, or the command line (`principal` = [`Principal::system`]).
    pub async fn add_user(
        &self,
        principal: &Principal,
        user: NewUser,
    ) -> Result<User, AccountError> {
        principal.require(Role::Admin, "adding users")?;
        user.check().map_err(AccountError::Invalid)?;
        let hash = hashed(user.password).await?;
        if !self
            .store
            .insert_user(&user.name, user.role, hash.as_deref())
            .await?
        {
            return Err(AccountError::Conflict(format!(
                "there is already a user {} (names are unique ignoring case)",
                user.name
            )));
        }
        self.audit
            .record(
                principal,
                "user.create",
                Some(&user.name),
                Some(user.role.as_str()),
            )
            .await?;
        self.user(&user.name).await
    }

    async fn user(&self, name: &str) -> Result<User, AccountError> {
        self.store
            .user(name)
            .await?
            .ok_or_else(|| AccountError::NotFound(format!("there is no user {name}")))
    }

    pub async fn update_user(
        &self,
        principal: &Principal,
        name: &str,
        change: UserChange,
    ) -> Result<User, AccountError> {
        principal.require(Role::Admin, "changing users")?;
        change.check().map_err(AccountError::Invalid)?;
        let hash = hashed(change.password).await?;
        if !self
            .store
            .update_user(name, change.role, hash.as_deref())
            .await?
        {
            return Err(AccountError::NotFound(format!("there is no user {name}")));
        }
        let detail = change.role.map(Role::as_str);
        self.audit
            .record(principal, "user.update", Some(name), detail)
            .await?;
        self.user(name).await
    }

    pub async fn delete_user(&self, principal: &Principal, name: &str) -> Result<(), AccountError> {
        principal.require(Role::Admin, "deleting users")?;
        if name.eq_ignore_ascii_case(&principal.user) {
            return Err(AccountError::Conflict(
                "you cannot delete yourself".to_string(),
            ));
        }
        if !self.store.delete_user(name).await? {
            return Err(AccountError::NotFound(format!("there is no user {name}")));
        }
        self.audit
            .record(principal, "user.delete", Some(name), None)
            .await?;
        Ok(())
    }

    /// Whether `name` is a user (grants name users).
    pub async fn exists(&self, name: &str) -> Result<bool, StoreError> {
        Ok(self.store.credentials(name).await?.is_some())
    }
}
