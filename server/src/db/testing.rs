//! Fresh databases of each backend for the stores' unit tests: SQLite in memory always,
//! PostgreSQL when `CSDLAB_TEST_PG_URL` names a cluster (an admin URL) — each test its
//! own new database there.

use sqlx::Connection;

use crate::db::{Connections, Database, Location};

/// Names a PostgreSQL cluster (an admin URL) the stores' tests also run on.
const PG_URL: &str = "CSDLAB_TEST_PG_URL";

/// A fresh, migrated PostgreSQL database with a pool of `connections` on the cluster
/// [`PG_URL`] names; `None`, and a note that `test` skipped it, without one.
pub async fn postgres(test: &str, connections: u32) -> Option<Database> {
    let Ok(admin) = std::env::var(PG_URL) else {
        eprintln!("{test}: PostgreSQL skipped ({PG_URL} is not set)");
        return None;
    };
    let name = format!("csdlab_test_{}", uuid::Uuid::now_v7().simple());
    let mut connection = sqlx::PgConnection::connect(&admin)
        .await
        .unwrap_or_else(|error| panic!("{PG_URL} cannot be reached: {error}"));
    sqlx::query(sqlx::AssertSqlSafe(format!("CREATE DATABASE {name}")))
        .execute(&mut connection)
        .await
        .unwrap();
    connection.close().await.unwrap();
    let location = Location::Postgres(with_database(&admin, &name));
    let connections = Connections {
        sqlite_readers: 1,
        postgres_pool: connections,
    };
    Some(Database::open(&location, connections).await.unwrap())
}

/// SQLite in memory, and a PostgreSQL database when there is a cluster.
pub async fn databases(test: &str) -> Vec<Database> {
    let mut databases = vec![Database::in_memory().await.unwrap()];
    databases.extend(postgres(test, 4).await);
    databases
}

/// `url` with database `name` in place of its own.
fn with_database(url: &str, name: &str) -> String {
    let (base, query) = url
        .split_once('?')
        .map_or((url, None), |(b, q)| (b, Some(q)));
    let authority = base.find("://").map_or(0, |i| i + 3);
    let path = base[authority..]
        .find('/')
        .map_or(base.len(), |i| authority + i);
    match query {
        Some(query) => format!("{}/{name}?{query}", &base[..path]),
        None => format!("{}/{name}", &base[..path]),
    }
}

#[test]
fn a_url_names_another_database() {
    for (url, expected) in [
        ("postgres://u@h:5/postgres", "postgres://u@h:5/x"),
        ("postgres://u@h", "postgres://u@h/x"),
        (
            "postgresql://h/db?sslmode=disable",
            "postgresql://h/x?sslmode=disable",
        ),
    ] {
        assert_eq!(with_database(url, "x"), expected);
    }
}
