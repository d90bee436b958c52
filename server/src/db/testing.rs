//! Fresh databases of each backend for the stores' unit tests: SQLite in memory, and a
//! new PostgreSQL database for each test, in the cluster `CSDLAB_TEST_PG_URL` names (an
//! admin URL) or else in a throwaway cluster this test process starts — the e2e
//! harness's, with `initdb` and `pg_ctl` as an unprivileged user, stopped and deleted
//! when the process ends.

use sqlx::Connection;

use crate::db::{Connections, Database, Location};

/// The e2e suite's throwaway clusters (its `PgCluster`), of which these tests use one.
#[allow(dead_code)]
#[path = "../../../tests/e2e/harness/postgres.rs"]
mod cluster;

/// Names a PostgreSQL cluster (an admin URL) the stores' tests run on instead of their
/// own.
const PG_URL: &str = "CSDLAB_TEST_PG_URL";

/// The admin URL of the cluster the tests run on: [`PG_URL`]'s, or a throwaway one's.
fn admin_url() -> String {
    std::env::var(PG_URL).unwrap_or_else(|_| cluster::shared().url("postgres"))
}

/// A fresh, migrated PostgreSQL database with a pool of `connections`; `test` names it
/// in failures.
pub async fn postgres(test: &str, connections: u32) -> Database {
    let admin = tokio::task::spawn_blocking(admin_url).await.unwrap();
    let name = format!("csdlab_test_{}", uuid::Uuid::now_v7().simple());
    let mut connection = sqlx::PgConnection::connect(&admin)
        .await
        .unwrap_or_else(|error| {
            panic!("{test}: the PostgreSQL cluster cannot be reached: {error}")
        });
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
    Database::open(&location, connections).await.unwrap()
}

/// SQLite in memory, and a fresh PostgreSQL database.
pub async fn databases(test: &str) -> Vec<Database> {
    vec![
        Database::in_memory().await.unwrap(),
        postgres(test, 4).await,
    ]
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
