//! The harness's throwaway PostgreSQL cluster: it keeps its data across a stop and a
//! start, refuses connections while stopped, and leaves nothing behind when dropped.

use sqlx::Connection;

use crate::harness::PgCluster;

#[tokio::test]
async fn a_throwaway_cluster_stops_starts_again_with_its_data_and_is_gone_when_dropped() {
    let cluster = PgCluster::start();
    let db = cluster.create_database();
    let url = cluster.url(&db);
    let mut connection = sqlx::PgConnection::connect(&url).await.unwrap();
    sqlx::query("CREATE TABLE kept (word TEXT NOT NULL)")
        .execute(&mut connection)
        .await
        .unwrap();
    sqlx::query("INSERT INTO kept VALUES ('fsynced')")
        .execute(&mut connection)
        .await
        .unwrap();
    connection.close().await.unwrap();

    cluster.stop();
    let refused = sqlx::PgConnection::connect(&url).await;
    assert!(refused.is_err(), "a stopped cluster takes no connection");
    cluster.start_again();
    let mut connection = sqlx::PgConnection::connect(&url).await.unwrap();
    let word: String = sqlx::query_scalar("SELECT word FROM kept")
        .fetch_one(&mut connection)
        .await
        .unwrap();
    assert_eq!(word, "fsynced");
    connection.close().await.unwrap();

    let dir = cluster.dir().to_path_buf();
    drop(cluster);
    assert!(!dir.exists(), "the cluster's files are deleted: {dir:?}");
    assert!(
        sqlx::PgConnection::connect(&url).await.is_err(),
        "the cluster is stopped"
    );
}
