# gustsweep container: build stage with the Rust toolchain, slim runtime stage with the binary.
#   docker build -f deploy/Dockerfile -t gustsweep .
#   docker build -f deploy/Dockerfile --build-arg VULKAN=1 -t gustsweep:gpu .   (Vulkan loader for GPU nodes)
FROM rust:1.89-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin sweep

FROM debian:bookworm-slim
ARG VULKAN=0
RUN if [ "$VULKAN" = "1" ]; then \
      apt-get update && apt-get install -y --no-install-recommends libvulkan1 && rm -rf /var/lib/apt/lists/*; \
    fi
COPY --from=build /src/target/release/sweep /usr/local/bin/sweep
COPY scenarios /opt/gustsweep/scenarios
ENTRYPOINT ["sweep"]
