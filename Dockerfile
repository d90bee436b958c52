# csdlab: the job service and its page. Build: docker build -t csdlab .
# Run:   docker run -p 8080:8080 -v csdlab-data:/data csdlab        (SQLite in the volume)
# Or on PostgreSQL, any number of nodes (README, "Many nodes on one PostgreSQL"):
#        docker run -p 8080:8080 -e CSDLAB_DB=postgres://csd:PASSWORD@db/csdlab csdlab
#        docker run -e CSDLAB_DB=postgres://csd:PASSWORD@db/csdlab -e CSDLAB_ROLE=worker csdlab

FROM rust:1-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY sim-core sim-core
COPY server server
COPY tests tests
COPY migrations migrations
# The build has no .git: `docker build --build-arg CSDLAB_COMMIT=$(git rev-parse HEAD) .`
# puts the commit in the receipts ("unknown" without it).
ARG CSDLAB_COMMIT=unknown
RUN cargo build --release --locked -p server --bin csdlab

FROM debian:bookworm-slim
RUN groupadd --system --gid 10001 csdlab \
    && useradd --system --uid 10001 --gid csdlab --home-dir /app --shell /usr/sbin/nologin csdlab \
    && mkdir -p /data \
    && chown csdlab:csdlab /data
WORKDIR /app
COPY --from=build /src/target/release/csdlab /usr/local/bin/csdlab
COPY static /app/static
ENV CSDLAB_LISTEN=0.0.0.0:8080 \
    CSDLAB_DB=/data/csdlab.db \
    CSDLAB_STATIC_DIR=/app/static \
    CSDLAB_AUTH=session \
    RUST_LOG=info
VOLUME /data
EXPOSE 8080
# The csdlab user, by number so that the host can resolve it.
USER 10001:10001
# SIGTERM (docker stop) makes csdlab return running jobs to the queue before it exits.
STOPSIGNAL SIGTERM
ENTRYPOINT ["/usr/local/bin/csdlab"]
CMD ["serve"]
