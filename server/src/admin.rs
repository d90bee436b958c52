//! The account commands: `csdlab users add|list`, `csdlab token create`,
//! `csdlab login-link`, and `csdlab backup`. Each opens the database (the account commands
//! migrate it), does one thing, and says only its result on stdout.

use std::io::BufRead;
use std::process::ExitCode;

use crate::accounts::model::{COMMAND_LINE, NewUser};
use crate::accounts::store::AccountStore;
use crate::accounts::{AccountError, AccountService, Principal, Role};
use crate::audit::Audit;
use crate::config::{BackupArgs, LoginLinkArgs, TokenCommand, UsersCommand};
use crate::db::{Connections, Database, Location, SqliteDatabase, StoreError};

/// Exit status for a command that could not do what it was asked.
const EXIT_FAILED: u8 = 1;

#[derive(Debug, thiserror::Error)]
enum CommandError {
    #[error(transparent)]
    Open(#[from] crate::db::OpenError),
    #[error("{}", describe(.0))]
    Account(#[from] AccountError),
    #[error("cannot read the password from standard input: {0}")]
    Stdin(std::io::Error),
    #[error(
        "csdlab backup copies a SQLite file; back a PostgreSQL database up with pg_dump \
         (see the README's deployment section)"
    )]
    BackupPostgres,
    #[error("{0} exists already; a backup writes a new file")]
    BackupExists(String),
    #[error("the backup path {0} is not UTF-8, which SQLite needs")]
    BackupPath(String),
    #[error("cannot copy the database: {0}")]
    Backup(#[from] StoreError),
    #[error("cannot write the backup {path}: {source}")]
    BackupFile {
        path: String,
        source: std::io::Error,
    },
}

fn describe(error: &AccountError) -> String {
    match error {
        AccountError::Invalid(errors) => errors
            .iter()
            .map(ToString::to_string)
            .collect::<Vec<_>>()
            .join("; "),
        other => other.to_string(),
    }
}

/// Runs `command` on the database at `db` with an account service.
fn with_accounts<F>(db: &Location, command: F) -> ExitCode
where
    F: AsyncFnOnce(AccountService) -> Result<String, CommandError>,
{
    run_command(async {
        let connections = Connections {
            sqlite_readers: 1,
            postgres_pool: 2,
        };
        let database = Database::open(db, connections).await?;
        let accounts = AccountService::new(AccountStore::new(&database), Audit::new(&database));
        let output = command(accounts).await;
        database.close().await;
        output
    })
}

/// Runs `command` to its end, and prints its output on stdout or its error on stderr.
fn run_command(command: impl Future<Output = Result<String, CommandError>>) -> ExitCode {
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(runtime) => runtime,
        Err(error) => {
            eprintln!("error: cannot start the async runtime: {error}");
            return ExitCode::from(EXIT_FAILED);
        }
    };
    match runtime.block_on(command) {
        Ok(output) => {
            println!("{output}");
            ExitCode::SUCCESS
        }
        Err(error) => {
            eprintln!("error: {error}");
            ExitCode::from(EXIT_FAILED)
        }
    }
}

pub fn users(command: UsersCommand) -> ExitCode {
    match command {
        UsersCommand::Add {
            name,
            role,
            password_stdin,
            db,
        } => {
            let password = if password_stdin {
                let mut line = String::new();
                match std::io::stdin().lock().read_line(&mut line) {
                    Ok(_) => Some(line.trim_end_matches(['\r', '\n']).to_string()),
                    Err(error) => {
                        eprintln!("error: {}", CommandError::Stdin(error));
                        return ExitCode::from(EXIT_FAILED);
                    }
                }
            } else {
                None
            };
            with_accounts(&db.db, async move |accounts| {
                let actor = Principal::system(COMMAND_LINE, Role::Admin);
                let user = NewUser {
                    name,
                    role,
                    password,
                };
                let user = accounts.add_user(&actor, user).await?;
                Ok(format!("{} {}", user.name, user.role.as_str()))
            })
        }
        UsersCommand::List { db } => with_accounts(&db.db, async |accounts| {
            let actor = Principal::system(COMMAND_LINE, Role::Admin);
            let users = accounts.users(&actor).await?;
            Ok(users
                .iter()
                .map(|user| format!("{} {}", user.name, user.role.as_str()))
                .collect::<Vec<_>>()
                .join("\n"))
        }),
    }
}

pub fn token(command: TokenCommand) -> ExitCode {
    let TokenCommand::Create {
        user,
        role,
        name,
        expires_days,
        db,
    } = command;
    with_accounts(&db.db, async move |accounts| {
        let created = accounts
            .create_token_for(&user, role, &name, expires_days)
            .await?;
        Ok(created.secret)
    })
}

pub fn login_link(args: LoginLinkArgs) -> ExitCode {
    with_accounts(&args.db.db, async move |accounts| {
        let secret = accounts.login_link(&args.user).await?;
        let base = args.public_url.trim_end_matches('/');
        Ok(format!("{base}/login?once={secret}"))
    })
}

/// `csdlab backup --db FILE --to OUT`: a consistent copy of the database, also while a
/// server runs on it. The copy is written beside OUT and renamed into place once it is
/// on disk, so that OUT, if it exists, is a whole backup.
pub fn backup(args: BackupArgs) -> ExitCode {
    run_command(async move {
        let shown = args.to.display().to_string();
        if args.to.exists() {
            return Err(CommandError::BackupExists(shown));
        }
        let mut partial = args.to.clone().into_os_string();
        partial.push(".partial");
        let partial = std::path::PathBuf::from(partial);
        if partial.to_str().is_none() {
            return Err(CommandError::BackupPath(shown));
        }
        let file_error = |source| CommandError::BackupFile {
            path: shown.clone(),
            source,
        };
        // A partial copy is what an interrupted backup left: never a backup.
        match std::fs::remove_file(&partial) {
            Err(error) if error.kind() != std::io::ErrorKind::NotFound => {
                return Err(file_error(error));
            }
            _ => {}
        }
        let Location::File(db) = &args.db else {
            return Err(CommandError::BackupPostgres);
        };
        let database = SqliteDatabase::open_existing(db).await?;
        let copied = database.vacuum_into(&partial).await;
        database.close().await;
        copied?;
        std::fs::File::open(&partial)
            .and_then(|file| file.sync_all())
            .and_then(|()| std::fs::rename(&partial, &args.to))
            .map_err(file_error)?;
        if let Some(dir) = args.to.parent().filter(|dir| !dir.as_os_str().is_empty()) {
            std::fs::File::open(dir)
                .and_then(|dir| dir.sync_all())
                .map_err(file_error)?;
        }
        Ok(shown)
    })
}
