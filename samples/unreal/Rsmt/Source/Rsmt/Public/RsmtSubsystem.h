#pragma once

#include "CoreMinimal.h"
#include "Async/Future.h"
#include "Subsystems/WorldSubsystem.h"
#include "RsmtRigMath.h"
#include "RsmtSubsystem.generated.h"

class URsmtCharacterComponent;

/// What the model's load task hands back to the game thread.
struct FRsmtLoadedModel
{
	/// The model's handle; 0 when it failed.
	rsmt_model Handle = 0;
	FString Error;
};

/// Owns the rsmt model for a game world and advances every URsmtCharacterComponent by each
/// tick's time in one batch (rsmt::ue::CharacterSet: the library's clock steps the model frames
/// and interpolates between them): a batch job whose parts run through ParallelFor on the task
/// graph's workers (URsmtSettings::bParallelStep, the default), or one rsmt_advance_batch call. The model loads on a thread-pool
/// task started in Initialize; components that begin play before it is ready wait for it.
UCLASS()
class RSMT_API URsmtSubsystem : public UTickableWorldSubsystem
{
	GENERATED_BODY()

public:
	virtual void Initialize(FSubsystemCollectionBase& Collection) override;
	virtual void Deinitialize() override;
	virtual bool DoesSupportWorldType(const EWorldType::Type WorldType) const override;
	virtual void Tick(float DeltaTime) override;
	virtual TStatId GetStatId() const override;

	/// The loaded model (null while it loads and when loading failed; the log says why).
	const rsmt::Model* GetModel() const { return Model.id() ? &Model : nullptr; }
	const rsmt::ue::CharacterSet& GetCharacters() const { return Characters; }

	/// Calls Component->StartCharacter() once the model has loaded: now when it has, else from
	/// the tick that finishes the load. Never when the load fails.
	void WhenModelReady(URsmtCharacterComponent* Component);
	void Join(URsmtCharacterComponent* Component, const rsmt::Character& Character);
	void Leave(URsmtCharacterComponent* Component, rsmt_character Character);

private:
	/// Takes the finished load's model (game thread) and starts the waiting components.
	void FinishLoad();

	TFuture<FRsmtLoadedModel> Loading;
	rsmt::Model Model;
	rsmt::ue::CharacterSet Characters;
	UPROPERTY()
	TArray<TObjectPtr<URsmtCharacterComponent>> Members;
	UPROPERTY()
	TArray<TObjectPtr<URsmtCharacterComponent>> Waiting;
};
